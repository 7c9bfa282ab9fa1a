"""Imported (for its side effect) before brax or mujoco.mjx: mujoco-mjx probes its optional Warp backend when it
is imported and prints "Failed to import warp: ..." and "Failed to import mujoco_warp: ..." wherever Warp is not
installed. The probe is imported here once with exactly those two lines dropped; anything else it prints is
passed on. Importing this module imports mujoco, so it must come after MUJOCO_GL is chosen (eval.py does)."""

import contextlib
import io
import sys

_DROPPED = ("Failed to import warp:", "Failed to import mujoco_warp:")

if "mujoco.mjx.warp" not in sys.modules:
    _out = io.StringIO()
    with contextlib.redirect_stdout(_out):
        try:
            import mujoco.mjx.warp  # noqa: F401  (the probe)
        except ImportError:
            pass
    for _line in _out.getvalue().splitlines():
        if not _line.startswith(_DROPPED):
            print(_line)
