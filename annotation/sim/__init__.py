"""Simulation without Django: supported MuJoCo environments, policies, rollouts and upload validation.

Modules: envs (ids and sizes), policies (random, scripted gait, TorchScript), rollout
(running a policy; the .npz trajectory format), validation (checking uploaded .npz files).

Importing this package sets MUJOCO_GL=egl unless it is already set, as annotation.rendering does:
the models import annotation.sim.envs, so this is usually where a process first imports mujoco,
which picks its GL backend then (headless rendering needs EGL).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
