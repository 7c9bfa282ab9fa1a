"""Orbax checkpoints of the full training state.

One checkpoint = the whole ``TrainState`` pytree (policy and value parameters, optimizer state including the
step count and injected learning rate, observation normaliser, update counter, RNG key, and, for an exact
resume, the environments' states and recurrent carries) plus the run's full config as JSON. Orbax writes each
step into a temporary directory and renames it when complete, so a checkpoint is either whole or absent.
Saves are synchronous (the next update donates the training state's buffers).
"""

from __future__ import annotations

import warnings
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
    shardings (e.g. a freshly initialised one); its values are not used, except for arrays the checkpoint does
    not have: a checkpoint written before a field was added to the state (e.g. a new entry of the
    environments' ``info``) still resumes, those arrays taking the target's values, with a warning naming
    them. Arrays of the checkpoint that the target lacks, or whose shapes differ, are an error."""
    with _manager(directory) as mngr:
        step = mngr.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {directory}")
        state_dir = Path(directory).resolve() / str(step) / "state"
        abstract, missing = _abstract_from_saved(state_dir, target)
        out = mngr.restore(step, args=ocp.args.Composite(state=ocp.args.StandardRestore(abstract),
                                                         config=ocp.args.JsonRestore()))
    leaves, treedef = jax.tree_util.tree_flatten_with_path(target)
    state = jax.tree_util.tree_unflatten(treedef, [
        leaf if _key(path) in missing or getattr(leaf, "size", 1) == 0 else _at(out["state"], path)
        for path, leaf in leaves])
    abstract_missing = sorted(_key(p) for p, leaf in leaves if _key(p) in missing and not hasattr(leaf, "device"))
    if abstract_missing:
        raise ValueError(f"checkpoint {state_dir.parent} has no {', '.join(abstract_missing)} and the target gives "
                         f"only its shape: pass a freshly initialised state to take the values from")
    if missing:
        warnings.warn(f"checkpoint {state_dir.parent} has no {', '.join(sorted(missing))} (written before "
                      f"{'these were' if len(missing) > 1 else 'this was'} part of the training state): "
                      f"taken from the freshly initialised state", stacklevel=2)
    return state, out["config"], step


def _name(k) -> str:
    """A key-path entry's name as Orbax writes it: a field name, a dict key or a sequence index."""
    return str(getattr(k, "name", getattr(k, "key", getattr(k, "idx", k))))


def _key(path) -> str:
    return ".".join(_name(k) for k in path)


def _at(tree, path):
    """The node of a saved tree (nested dicts and lists, as Orbax reads it) at a target's key path; KeyError
    where the saved tree has none."""
    for k in path:
        if isinstance(tree, (list, tuple)):
            i = getattr(k, "idx", None)
            if i is None or i >= len(tree):
                raise KeyError(_key(path))
            tree = tree[i]
        else:
            if not isinstance(tree, dict) or _name(k) not in tree:
                raise KeyError(_key(path))
            tree = tree[_name(k)]
    return tree


def _abstract_from_saved(state_dir: Path, target):
    """The restore item in the saved tree's own structure (shapes and dtypes from the checkpoint, shardings
    from ``target``), and the key paths of ``target``'s arrays that the checkpoint lacks."""
    saved = ocp.StandardCheckpointer().metadata(state_dir).item_metadata
    saved = saved.tree if hasattr(saved, "tree") else saved
    item = jax.tree.map(lambda m: None, saved)          # same structure, filled below
    missing, used = set(), set()
    for path, leaf in jax.tree_util.tree_flatten_with_path(target)[0]:
        try:
            meta = _at(saved, path)
        except KeyError:
            missing.add(_key(path))
            continue
        used.add(_key(path))
        if getattr(leaf, "size", 1) != 0 and tuple(meta.shape) != tuple(leaf.shape):
            raise ValueError(f"checkpoint {state_dir.parent}: {_key(path)} has shape {tuple(meta.shape)}, the "
                             f"training state expects {tuple(leaf.shape)} (a different configuration?)")
        item = _set(item, path, jax.ShapeDtypeStruct(meta.shape, meta.dtype,
                                                     sharding=getattr(leaf, "sharding", None)))
    extra = sorted(_key(p) for p, _ in jax.tree_util.tree_flatten_with_path(saved)[0] if _key(p) not in used)
    if extra:
        raise ValueError(f"checkpoint {state_dir.parent} holds {', '.join(extra[:8])}"
                         f"{' ...' if len(extra) > 8 else ''}, which the training state has no place for "
                         f"(a different configuration or network?)")
    return item, missing


def _set(tree, path, value):
    if not path:
        return value
    k, rest = path[0], path[1:]
    if isinstance(tree, list):
        tree = list(tree)
        tree[k.idx] = _set(tree[k.idx], rest, value)
        return tree
    return {**tree, _name(k): _set(tree[_name(k)], rest, value)}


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
