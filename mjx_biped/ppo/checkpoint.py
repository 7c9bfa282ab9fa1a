"""Orbax checkpoints of the full training state.

One checkpoint = the whole ``TrainState`` pytree (policy and value parameters, optimizer state including the
step count and injected learning rate, observation normaliser, update counter, RNG key, and, for an exact
resume, the environments' states and recurrent carries) plus the run's full config as JSON. Orbax writes each
step into a temporary directory and renames it when complete, so a checkpoint is either whole or absent.
Saves are synchronous (the next update donates the training state's buffers).
"""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp
import orbax.checkpoint as ocp


def _fill_empty(tree):
    """Orbax cannot write zero-size arrays (MJX Data has some, e.g. ``act`` when there are no actuator
    states): they are stored as a one-element placeholder and put back from the target on restore."""
    return jax.tree.map(lambda x: jnp.zeros((1,), x.dtype) if getattr(x, "size", 1) == 0 else x, tree)


# Characters in a directory path under which Orbax writes a checkpoint that it then cannot open (the restore
# fails with tensorstore's NOT_FOUND for every array; tests/test_checkpoint_portable.py): refused up front,
# before hours of training.
UNSAFE_PATH_CHARS = "[]\\"


def check_path(directory) -> None:
    """Raise ValueError when ``directory``'s absolute path holds a character of ``UNSAFE_PATH_CHARS``."""
    path = str(Path(directory).resolve())
    bad = sorted({ch for ch in path if ch in UNSAFE_PATH_CHARS})
    if bad:
        raise ValueError(f"checkpoint directory {path!r} contains {' '.join(map(repr, bad))}: Orbax writes "
                         f"checkpoints there that it cannot read back; choose a path without "
                         f"{' '.join(map(repr, UNSAFE_PATH_CHARS))}")


def _manager(directory, keep: int | None = 3) -> ocp.CheckpointManager:
    check_path(directory)
    options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True, enable_async_checkpointing=False)
    return ocp.CheckpointManager(Path(directory).resolve(), options=options)


def save(directory, step: int, train_state, config: dict, keep: int | None = 3) -> Path:
    """Write checkpoint ``step`` (the update counter) under ``directory``; returns its path."""
    with _manager(directory, keep) as mngr:
        mngr.save(step, args=ocp.args.Composite(state=ocp.args.StandardSave(_fill_empty(train_state)),
                                                config=ocp.args.JsonSave(config)), force=True)
        mngr.wait_until_finished()
    return Path(directory) / str(step)


def latest_step(directory) -> int | None:
    if not Path(directory).exists():
        return None
    with _manager(directory) as mngr:
        return mngr.latest_step()


def restore(directory, target, step: int | None = None):
    """Restore (train_state, config_dict, step). ``target``: a TrainState of the right structure and
    shardings (e.g. a freshly initialised one); its values are not used."""
    with _manager(directory) as mngr:
        step = mngr.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {directory}")
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, _fill_empty(target))
        out = mngr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract),
                                                         config=ocp.args.JsonRestore()))
    state = jax.tree.map(lambda t, r: t if getattr(t, "size", 1) == 0 else r, target, out["state"])
    return state, out["config"], step


def _local_target(state_dir: Path):
    """The checkpoint's arrays as shapes and dtypes placed on this process's first device: a checkpoint keeps
    the shardings it was written with (e.g. ``cuda:0``), which another machine (a CPU) cannot restore to."""
    tree = ocp.StandardCheckpointer().metadata(state_dir).item_metadata
    device = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    return jax.tree.map(lambda m: jax.ShapeDtypeStruct(m.shape, m.dtype, sharding=device), tree)


def restore_params(directory, step: int | None = None) -> tuple[dict, dict, int]:
    """For evaluation code: (arrays as a nested dict, on this process's first device, without a target;
    config dict, step). Checkpoints written on any device (a GPU's) load on any other."""
    with _manager(directory) as mngr:
        step = mngr.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {directory}")
        target = _local_target(Path(directory).resolve() / str(step) / "state")
        out = mngr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(target),
                                                         config=ocp.args.JsonRestore()))
    return out["state"], out["config"], step
