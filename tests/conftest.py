"""Test-session settings that must precede the first ``import mujoco``."""

import os

# Offscreen rendering on a CPU-only machine (Debian package libosmesa6); MuJoCo reads this on import.
os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
