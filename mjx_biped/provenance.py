"""What every run writes beside its outputs: package versions, device, git commit, time, command line."""

from __future__ import annotations

import datetime
import importlib.metadata
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

PACKAGES = ("jax", "jaxlib", "mujoco", "mujoco-mjx", "brax", "flax", "optax", "orbax-checkpoint", "numpy",
            "scipy", "ezc3d", "evosax", "pybullet")


def package_versions() -> dict[str, str]:
    out = {}
    for name in PACKAGES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return out


def git_commit() -> str | None:
    try:
        root = Path(__file__).resolve().parent.parent
        return subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                              timeout=5).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def host_cpu() -> dict:
    """The host's CPU model (``/proc/cpuinfo``; None where it cannot be read) and the cores this process may use:
    compilation and the host side of a run scale with them, so timings record them."""
    model = None
    try:
        with open("/proc/cpuinfo") as f:
            model = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), None)
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"model": model, "cores_available": cores}


def run_info() -> dict:
    import jax
    devices = jax.devices()
    return {
        "time_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "argv": sys.argv,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "devices": [str(d) for d in devices],
        "device_kinds": sorted({d.device_kind for d in devices}),
        "host_cpu": host_cpu(),
        "compilation_cache_dir": jax.config.jax_compilation_cache_dir,   # None: everything compiled afresh
        "git_commit": git_commit(),
        "versions": package_versions(),
    }


def write_run_info(path, config: dict, seed: int | None = None) -> Path:
    """Write ``{"config": ..., "seed": ..., **run_info()}`` as JSON (atomically)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps({"config": config, "seed": seed, **run_info()}, indent=2, default=str))
    tmp.replace(path)
    return path


def check_not_shipped(path, replace_shipped: bool, flag: str = "--replace-shipped") -> Path:
    """``path`` unless it is an existing file under the shipped ``assets/`` and ``replace_shipped`` is off:
    commands that write data default to new files under ``runs/`` and replace a shipped asset only when asked."""
    from mjx_biped import ASSETS_DIR
    path = Path(path)
    inside = path.resolve().is_relative_to(Path(ASSETS_DIR).resolve())
    if inside and path.exists() and not replace_shipped:
        raise FileExistsError(f"{path} is a shipped asset; pass {flag} to replace it, or write elsewhere (--out)")
    return path


def default_output(stem: str, suffix: str) -> Path:
    """A new output path runs/<stem>-<UTC time><suffix> (what data-writing commands default to)."""
    stamp = datetime.datetime.now(datetime.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    return Path("runs") / f"{stem}-{stamp}{suffix}"
