"""The one loader of trained policies (evaluation, parity, export and tests all use it); no environment and no
optimizer state are needed.

    pol = load_policy("runs/config1-gpu-.../")           # a run directory, its checkpoints/ or one step
    act = make_inference_fn(pol.nets, deterministic=True)
    carry, action = act(pol.normalizer, pol.params, pol.nets.initial_carry(B), obs, reset)

``python -m mjx_biped.ppo.policy export RUN_DIR OUT_DIR`` writes a small policy-only checkpoint (parameters,
normaliser, config; no optimizer or environment state) that ``load_policy`` reads the same way, for shipping
in ``assets/checkpoints/``, with the run's record beside it (``RECORD_FILES``: config, provenance, metrics,
training curve). RUN_DIR a population (``population.json``, ``train.py --seeds`` or several ``--config``):
every member with a checkpoint is exported to ``OUT_DIR/<name>/seed<k>``, the layout of the run directory.

``reset`` (float/bool per environment) zeroes the recurrent state where an episode starts; the MLP ignores
it. The inference function is pure and jittable (batched: obs is [B, obs_size]).
"""

from __future__ import annotations

import dataclasses
import shutil
import sys
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
from mjx_biped import _quiet_warp  # noqa: F401  (before brax / mujoco.mjx: silences Warp's probe)
from brax.training.acme import running_statistics

from mjx_biped.ppo import checkpoint as ckpt_lib
from mjx_biped.ppo.configs import TrainConfig
from mjx_biped.ppo.networks import ActorCritic, make_actor_critic

# The small files of a run directory that an export copies beside the policy (those present).
RECORD_FILES = ("config.json", "run.json", "run_resumed.json", "metrics.csv", "summary.json", "training_curve.png",
                "stopped.json")


@dataclasses.dataclass
class LoadedPolicy:
    """A checkpoint's policy: its training config, networks (static structure), parameters, observation
    normaliser (brax ``NestedMeanStd``), step and metadata. ``networks.make_inference_fn(nets,
    deterministic=True)`` acts with it (what ``mjx_biped.eval.policy.Policy`` does)."""
    config: TrainConfig
    nets: ActorCritic
    params: Any
    normalizer: Any
    step: int
    meta: dict


def checkpoint_dir(path) -> tuple[Path, int | None]:
    """(orbax manager directory, step or None for the latest) of a checkpoint path: a training run directory
    (holding ``checkpoints/``), an orbax directory (holding numbered steps) or one numbered step inside it.
    Raises FileNotFoundError / ValueError naming the path otherwise."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"checkpoint {str(path)!r} does not exist")
    if not path.is_dir():
        raise ValueError(f"checkpoint {str(path)!r} is not a directory (expected a training run directory, "
                         f"its checkpoints/ directory, or one numbered step)")
    if (path / "checkpoints").is_dir():
        return path / "checkpoints", None
    if any(p.is_dir() and p.name.isdigit() for p in path.iterdir()):
        return path, None
    if path.name.isdigit():
        return path.parent, int(path.name)
    raise ValueError(f"{str(path)!r} holds no checkpoint (no checkpoints/ directory and no numbered step "
                     f"directories)")


def is_checkpoint(path) -> bool:
    try:
        checkpoint_dir(path)
        return True
    except (FileNotFoundError, ValueError):
        return False


def mean_std(norm) -> running_statistics.NestedMeanStd:
    """An observation normaliser (a checkpoint's ``{"mean", "std"}`` dict, brax's running-statistics state or
    a ``NestedMeanStd``) as the ``NestedMeanStd`` that ``running_statistics.normalize`` reads."""
    get = (lambda k: norm[k]) if isinstance(norm, dict) else (lambda k: getattr(norm, k))
    return running_statistics.NestedMeanStd(mean=jnp.asarray(get("mean")), std=jnp.asarray(get("std")))


def _restore(path, step):
    directory, path_step = checkpoint_dir(path)
    return ckpt_lib.restore_params(directory, path_step if step is None else step)


def load_policy(path, step: int | None = None) -> LoadedPolicy:
    """The policy of a checkpoint path (see ``checkpoint_dir``) at ``step`` (default: the path's step, or the
    latest). A checkpoint whose metadata this code cannot read raises a ValueError naming the path."""
    state, meta, step = _restore(path, step)
    try:
        cfg = TrainConfig.from_dict(meta["train_config"])
        nets = make_actor_critic(cfg.network, meta["observation_size"], meta["action_size"],
                                 cfg.ppo.normalize_observations)
    except (KeyError, TypeError) as e:
        raise ValueError(f"{str(path)!r} is not a policy checkpoint of this code (its metadata lacks or "
                         f"mismatches {e})") from e
    params = jax.tree.map(jnp.asarray, state["params"])
    return LoadedPolicy(cfg, nets, params, mean_std(state["normalizer"]), int(step), meta)


def export_policy(path, out_dir, step: int | None = None, record: bool = True) -> Path:
    """Write parameters + normaliser (mean, std) + metadata of a training checkpoint as a policy checkpoint;
    ``record``: when ``path`` is a run directory, copy its ``RECORD_FILES`` into ``out_dir`` too."""
    state, meta, step = _restore(path, step)
    norm = mean_std(state["normalizer"])
    small = {"params": state["params"], "normalizer": {"mean": norm.mean, "std": norm.std}}
    meta = dict(meta, exported_from=str(Path(path).resolve()), exported_step=int(step))
    if (Path(out_dir) / str(step)).exists():
        raise FileExistsError(f"{str(Path(out_dir) / str(step))!r} exists: step {step} is already exported there "
                              f"(remove it or export elsewhere)")
    out = ckpt_lib.save(Path(out_dir), int(step), small, meta, keep=None)
    if record and (Path(path) / "checkpoints").is_dir():
        for name in RECORD_FILES:
            if (Path(path) / name).is_file():
                shutil.copy2(Path(path) / name, Path(out_dir) / name)
    return out


def export_population(run_dir, out_dir, log=print) -> list[Path]:
    """Export every member of the population at ``run_dir`` that has a checkpoint to ``out_dir/<name>/seed<k>``
    (its latest step, with its record files; ``population.json`` copied too); returns the written checkpoint
    paths. Members without a checkpoint yet (e.g. a program that a time limit kept from starting) are skipped
    with a line. Raises ValueError when ``run_dir`` is no population, FileNotFoundError when no member has a
    checkpoint."""
    from mjx_biped.ppo import population
    run_dir, out_dir = Path(run_dir), Path(out_dir)
    members = population.read(run_dir)
    if members is None:
        raise ValueError(f"{str(run_dir)!r} is not a population (no {population.POPULATION_FILE})")
    written = []
    for m in members:
        rel = m.relative_to(run_dir)
        if not (m / "checkpoints").is_dir() or ckpt_lib.latest_step(m / "checkpoints") is None:
            log(f"skipped {rel}: no checkpoint yet")
            continue
        written.append(export_policy(m, out_dir / rel))
        log(f"wrote {written[-1]}" + (" (member stopped for non-finite values)" if population.is_stopped(m) else ""))
    if not written:
        raise FileNotFoundError(f"no member of the population {str(run_dir)!r} has a checkpoint")
    shutil.copy2(run_dir / population.POPULATION_FILE, out_dir / population.POPULATION_FILE)
    return written


def _main(argv=None) -> int:
    import argparse
    from mjx_biped.ppo import population
    ap = argparse.ArgumentParser(description="export a policy-only checkpoint")
    sub = ap.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("export", description="a policy-only checkpoint of RUN_DIR (a run directory, its "
                       "checkpoints/ or one step) in OUT_DIR, with the run's record files; a population's members "
                       "(RUN_DIR holds population.json) each in OUT_DIR/<name>/seed<k>")
    e.add_argument("run_dir")
    e.add_argument("out_dir")
    e.add_argument("--step", type=int, help="that update's checkpoint (default: the latest; not for a population)")
    args = ap.parse_args(argv)
    try:
        if population.read(args.run_dir) is not None:
            if args.step is not None:
                raise ValueError(f"--step {args.step} names one checkpoint, but {args.run_dir!r} is a population: "
                                 f"export one member's directory (<name>/seed<k>) with --step, or the population "
                                 f"without it")
            export_population(args.run_dir, args.out_dir)
        else:
            print(f"wrote {export_policy(args.run_dir, args.out_dir, args.step)}")
    except (OSError, ValueError) as err:
        print(f"export: error: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
