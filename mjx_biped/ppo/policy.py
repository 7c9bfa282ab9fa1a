"""Load a trained policy from a checkpoint for evaluation (no environment, no optimizer needed).

    pol = load_policy("runs/config1-gpu-.../")           # a run directory or its checkpoints/ directory
    carry = pol.initial_carry(num_envs)
    carry, action = pol.act(carry, obs, reset)            # deterministic (the Gaussian's mean, clipped)

``python -m mjx_biped.ppo.policy export RUN_DIR OUT_DIR`` writes a small policy-only checkpoint (parameters,
normaliser, config; no optimizer or environment state) that ``load_policy`` reads the same way, for shipping
in ``assets/checkpoints/``.

``reset`` (float/bool per environment) zeroes the recurrent state where an episode starts; the MLP ignores
it. ``act`` is pure and jittable (vmap over environments is already built in: obs is [B, obs_size]).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
from mjx_biped import _quiet_warp  # noqa: F401  (before brax / mujoco.mjx: silences Warp's probe)
from brax.training.acme import running_statistics

from mjx_biped.ppo import checkpoint as ckpt_lib
from mjx_biped.ppo.configs import TrainConfig
from mjx_biped.ppo.networks import ActorCritic, make_actor_critic


@dataclasses.dataclass
class LoadedPolicy:
    config: TrainConfig
    nets: ActorCritic
    params: Any
    normalizer: Any
    step: int
    meta: dict

    def initial_carry(self, batch: int):
        return self.nets.initial_carry(batch)

    def act(self, carry, obs, reset, key=None, deterministic: bool = True):
        carry, dist_params, _ = self.nets.step(self.normalizer, self.params, carry, obs,
                                               jnp.asarray(reset, jnp.float32))
        if deterministic:
            return carry, self.nets.distribution.mode(dist_params)
        return carry, self.nets.distribution.sample(dist_params, key)


def _checkpoint_dir(path) -> Path:
    path = Path(path)
    return path / "checkpoints" if (path / "checkpoints").is_dir() else path


def load_policy(path, step: int | None = None) -> LoadedPolicy:
    state, meta, step = ckpt_lib.restore_params(_checkpoint_dir(path), step)
    cfg = TrainConfig.from_dict(meta["train_config"])
    nets = make_actor_critic(cfg.network, meta["observation_size"], meta["action_size"],
                             cfg.ppo.normalize_observations)
    norm = state["normalizer"]
    get = (lambda k: norm[k]) if isinstance(norm, dict) else (lambda k: getattr(norm, k))
    normalizer = running_statistics.NestedMeanStd(mean=jnp.asarray(get("mean")), std=jnp.asarray(get("std")))
    params = jax.tree.map(jnp.asarray, state["params"])
    return LoadedPolicy(cfg, nets, params, normalizer, int(step), meta)


def export_policy(path, out_dir, step: int | None = None) -> Path:
    """Write parameters + normaliser (mean, std) + metadata of a training checkpoint as a policy checkpoint."""
    state, meta, step = ckpt_lib.restore_params(_checkpoint_dir(path), step)
    norm = state["normalizer"]
    get = (lambda k: norm[k]) if isinstance(norm, dict) else (lambda k: getattr(norm, k))
    small = {"params": state["params"], "normalizer": {"mean": get("mean"), "std": get("std")}}
    meta = dict(meta, exported_from=str(Path(path).resolve()), exported_step=int(step))
    return ckpt_lib.save(Path(out_dir), int(step), small, meta, keep=None)


def _main(argv=None) -> int:
    import argparse
    ap = argparse.ArgumentParser(description="export a policy-only checkpoint")
    sub = ap.add_subparsers(dest="cmd", required=True)
    e = sub.add_parser("export")
    e.add_argument("run_dir")
    e.add_argument("out_dir")
    e.add_argument("--step", type=int)
    args = ap.parse_args(argv)
    out = export_policy(args.run_dir, args.out_dir, args.step)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
