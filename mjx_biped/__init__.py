"""mjx_biped: human-imitated planar biped locomotion on MuJoCo MJX.

Package layout (one direction of data flow):
  gait/     corpus -> Fourier cycles -> generator -> reference(params, speed, legs, phase)
  model.py  MJCF loading and the one joint / actuator index map
  terrain.py, env/, ppo/, eval/, parity/
"""

import os
from pathlib import Path

__version__ = "0.1.0"

PACKAGE_DIR = Path(__file__).resolve().parent
# Shipped assets (MJCF, gait corpus, generator parameters, checkpoints) live next to the package in the
# source tree. MJX_BIPED_ASSETS overrides the location (e.g. when the package is installed elsewhere).
ASSETS_DIR = Path(os.environ.get("MJX_BIPED_ASSETS", PACKAGE_DIR.parent / "assets"))
