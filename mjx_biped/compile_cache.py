"""Opt-in persistent XLA compilation cache: ``--compile-cache DIR`` of ``train.py`` and ``eval.py``.

A second run of the same configuration (same shapes, same JAX / XLA, same device kind) loads its compiled
update and rollouts from DIR instead of compiling them again. Off by default, so that the timings a run prints
and records include compilation unless asked otherwise; the run's ``run.json`` names the cache directory used.
"""

from __future__ import annotations

from pathlib import Path


def enable(path: str | Path) -> Path:
    """Point JAX's persistent compilation cache at ``path`` (created if missing) for every later compilation
    of this process that takes at least a second. Raises ValueError (naming the path) for a path that cannot be
    a directory."""
    import jax

    p = Path(path).expanduser()
    if p.exists() and not p.is_dir():
        raise ValueError(f"--compile-cache {str(path)!r} is a file; expected a directory (created if missing)")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"--compile-cache {str(path)!r}: cannot create the directory ({e})") from e
    jax.config.update("jax_compilation_cache_dir", str(p))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return p
