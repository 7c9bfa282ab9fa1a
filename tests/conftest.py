"""Test-session settings that must precede the first ``import mujoco`` or the first compilation."""

import atexit
import os
import shutil
import tempfile

# Offscreen rendering on a CPU-only machine (Debian package libosmesa6); MuJoCo reads this on import.
os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

# A persistent XLA compilation cache for this test session only (a new empty directory, removed at exit):
# tests that build the same program (the same environment step under another jit, the same update) load it
# instead of compiling it again; the command-line tests' subprocesses share it through JAX's environment
# variables. Nothing carries over between runs.
from mjx_biped import compile_cache  # noqa: E402

_CACHE_DIR = tempfile.mkdtemp(prefix="mjx_biped_test_xla_cache_")
atexit.register(shutil.rmtree, _CACHE_DIR, ignore_errors=True)
os.environ["JAX_COMPILATION_CACHE_DIR"] = _CACHE_DIR
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "1"
os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "0"
compile_cache.enable(_CACHE_DIR)
