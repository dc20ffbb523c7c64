"""Simulation without Django: supported MuJoCo environments, policies, rollouts and upload validation.

Modules: envs (ids and sizes), policies (random, scripted gait, TorchScript), rollout
(running a policy; the .npz trajectory format), validation (checking uploaded .npz files).
"""
