"""Policies for evaluation: a trained checkpoint restored through the ppo package, or an untrained one.

Everything goes through ``mjx_biped.ppo``'s own pieces: ``policy.load_policy`` (the one loader) restores a
checkpoint (config, networks, parameters, normaliser), ``networks.make_actor_critic`` builds an untrained one, and
``networks.make_inference_fn(deterministic=True)`` gives the action (the distribution's mode = the clipped mean
of the Gaussian) with the observation normaliser. A recurrent policy's hidden state is carried by the
rollout and zeroed on the first step of every trial.

A checkpoint path may be: a training run directory (holding ``checkpoints/``), an orbax checkpoint directory
(holding numbered steps), or one numbered step inside it. ``find_checkpoints(dir)`` lists the checkpoints
under ``assets/checkpoints/`` (or any directory): every sub-directory that is one of those.
"""

from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from mjx_biped import _quiet_warp  # noqa: F401  (before brax / mujoco.mjx: silences Warp's probe)
from brax.training.acme import running_statistics, specs

from mjx_biped import ASSETS_DIR
from mjx_biped import model as model_lib
from mjx_biped.env import observation as obs_lib
from mjx_biped.ppo import networks as net_lib
from mjx_biped.ppo import policy as policy_lib
from mjx_biped.ppo.configs import ConfigError, TrainConfig, describe

CHECKPOINTS_DIR = ASSETS_DIR / "checkpoints"


@dataclasses.dataclass(frozen=True)
class Policy:
    """A deterministic policy: ``nets`` (static structure), ``params`` and ``normalizer`` (jit arguments).

    ``config``: the training run's TrainConfig (its ``env_overrides`` define the environment the policy was
    trained in; evaluation keeps them and replaces only the terrain, commands and durations).
    ``label``: a display name; ``group``: checkpoints of one configuration (same name and torso mode) share it,
    so figures can average over their seeds; ``source``: where it came from ("untrained (seed 0)" or a path).
    """
    nets: Any
    params: Any
    normalizer: Any
    config: TrainConfig
    label: str
    group: str
    source: str
    step: int | None = None

    def fingerprint(self) -> str:
        """sha256 over the parameters and the observation normaliser (dtype, shape and bytes of every leaf in
        tree order): the same for the same weights wherever and from whichever copy they were loaded, so that
        results of one policy stored by several evaluations can be matched (``mjx_biped.eval.combine``)."""
        h = hashlib.sha256()
        for leaf in jax.tree.leaves((self.params, self.normalizer)):
            a = np.ascontiguousarray(np.asarray(leaf))
            h.update(f"{a.dtype.str}{a.shape}".encode())
            h.update(a.tobytes())
        return h.hexdigest()

    @property
    def env_overrides(self) -> dict:
        return dict(self.config.env_overrides)

    @property
    def torso_actuation(self) -> str:
        return self.env_overrides.get("torso_actuation", "world")

    @property
    def arch_key(self) -> tuple:
        """Policies with equal keys share compiled rollouts (parameters are arguments, not constants)."""
        return (self.nets.config, self.nets.observation_size, self.nets.action_size,
                self.config.ppo.normalize_observations)

    env_step = "step"          # the BipedEnv method that applies the action (rollout.policy_scan)

    def apply_fn(self):
        """``(norm, params, carry, obs[B, D], reset[B]) -> (carry, action[B, nu])``, deterministic."""
        return net_lib.make_inference_fn(self.nets, deterministic=True)

    def act_fn(self):
        """``(norm, params, carry, state[B], reset[B]) -> (carry, action[B, nu])``: ``apply_fn`` on the batched
        environment state's observation (what the evaluation rollouts call)."""
        apply = self.apply_fn()
        return lambda norm, params, carry, state, reset: apply(norm, params, carry, state.obs, reset)


def _group(cfg: TrainConfig) -> str:
    torso = cfg.env_overrides.get("torso_actuation", "world")
    return f"{cfg.name} [torso={torso}]"


def _build_nets(cfg: TrainConfig):
    if cfg.env != "biped":
        raise ValueError(f"the checkpoint was trained on env {cfg.env!r}; evaluation needs the biped env")
    torso = cfg.env_overrides.get("torso_actuation", "world")
    action_size = len(model_lib.actuated_joints(torso))
    nets = net_lib.make_actor_critic(cfg.network, obs_lib.OBS_SIZE, action_size, cfg.ppo.normalize_observations)
    return nets


def _init_normalizer():
    return running_statistics.init_state(specs.Array((obs_lib.OBS_SIZE,), jnp.dtype("float32")))


def untrained(name: str = "config1", seed: int = 0, env_overrides: dict | None = None) -> Policy:
    """A freshly initialised (untrained) policy of configuration ``name``: for tests and benchmarks only.
    It goes through the same network builders and inference function as a restored checkpoint."""
    from mjx_biped.ppo.configs import make_config
    cfg = make_config(name, env_overrides=env_overrides)
    nets = _build_nets(cfg)
    params = nets.init(jax.random.PRNGKey(seed))
    return Policy(nets, params, policy_lib.mean_std(_init_normalizer()), cfg, label=f"untrained {name} (seed {seed})",
                  group=f"untrained {_group(cfg)}", source=f"untrained (seed {seed})")


def load(path, label: str | None = None) -> Policy:
    """Restore a trained policy (parameters and normaliser) from a checkpoint path (see the module doc)
    through the one loader, ``mjx_biped.ppo.policy.load_policy``, and check that it fits the biped."""
    path = Path(path)
    lp = policy_lib.load_policy(path)
    cfg = lp.config
    if cfg.env != "biped":
        raise ValueError(f"{str(path)!r} was trained on env {cfg.env!r}; evaluation needs the biped env")
    expect = len(model_lib.actuated_joints(cfg.env_overrides.get("torso_actuation", "world")))
    if lp.nets.action_size != expect or lp.nets.observation_size != obs_lib.OBS_SIZE:
        raise ValueError(f"{str(path)!r}: network sizes (obs {lp.nets.observation_size}, actions "
                         f"{lp.nets.action_size}) do not fit the biped (obs {obs_lib.OBS_SIZE}, actions {expect})")
    template = lp.nets.init(jax.random.PRNGKey(0))
    same = jax.tree.structure(template) == jax.tree.structure(lp.params) and all(
        jnp.shape(a) == jnp.shape(b) for a, b in zip(jax.tree.leaves(template), jax.tree.leaves(lp.params)))
    if not same:
        raise ValueError(f"{str(path)!r}: the stored parameters do not fit network {cfg.network}")
    try:
        desc = describe(cfg.name)
    except ConfigError:   # a name this version does not know: shown as it is
        desc = cfg.name
    return Policy(lp.nets, lp.params, lp.normalizer, cfg,
                  label=label or f"{path.name} ({cfg.name}, step {lp.step})", group=_group(cfg),
                  source=f"{path.resolve()} (step {lp.step}; {desc})", step=lp.step)


is_checkpoint = policy_lib.is_checkpoint


def find_checkpoints(directory=CHECKPOINTS_DIR) -> list[Path]:
    """Checkpoint paths directly under ``directory`` (sorted by name); [] if it does not exist."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    if is_checkpoint(directory) and not any(is_checkpoint(p) for p in directory.iterdir() if p.is_dir()
                                            and not p.name.isdigit()):
        return [directory]
    return sorted(p for p in directory.iterdir() if p.is_dir() and not p.name.isdigit() and is_checkpoint(p))
