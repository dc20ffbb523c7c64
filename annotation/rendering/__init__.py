"""MuJoCo offscreen rendering of trajectory segments to browser video, posters and small frames (no Django).

Importing this package sets MUJOCO_GL=egl unless it is already set; that only takes
effect if nothing has imported mujoco yet (see annotation.rendering.renderer).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
