"""A small pure-JAX brax ``Env`` with the biped environment's interface, for testing and benchmarking the
trainer quickly. It is not the biped and nothing trained on it is shipped.

A cart on a line carries an inverted pendulum (the "torso"); it must move at a commanded speed drawn per
episode while keeping the pendulum near a periodic reference angle (a stand-in for the gait reference).
Same interface as the biped env: actions in [-1, 1]; ``info["progress"]`` read for the imitation-decay
weights (w_imitation = 1 - alpha p, w_gait = 1 + alpha p); ``metrics["reward/<term>"]`` and
``metrics["speed_mps"]`` / ``metrics["speed_cmd_mps"]``; termination (pendulum past 0.8 rad) with the reward set to -10; and the
ablation switches of the biped's config (``rsi``, ``imitation_reward``, ``reference_in_observation``).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from mjx_biped import _quiet_warp  # noqa: F401  (before brax / mujoco.mjx: silences Warp's probe)
from brax.envs.base import Env, State

from mjx_biped.env.config import env_with_member_values


@dataclasses.dataclass(frozen=True)
class ToyEnvConfig:
    dt_s: float = 0.05
    episode_length: int = 100           # control steps (5 s)
    speed_range_mps: tuple = (0.0, 2.0)
    imitation_decay_alpha: float = 0.0
    rsi: bool = True
    imitation_reward: bool = True
    reference_in_observation: bool = True
    action_size: int = 2

    # not a field (no annotation): the biped's paths of the same switches (mjx_biped.config_tree), so that the
    # training configurations' environment overrides (``ppo.configs.CONFIGS``) apply to both environments
    ALIASES = {"reward.imitation_decay_alpha": "imitation_decay_alpha", "reset.rsi": "rsi",
               "reward.imitation_reward": "imitation_reward"}


# the fields that may differ between the members of one program (as mjx_biped.env.config.MEMBER_DATA_FIELDS)
MEMBER_DATA_FIELDS = ("imitation_decay_alpha", "rsi", "imitation_reward", "reference_in_observation")


class ToyEnv(Env):
    def __init__(self, config: ToyEnvConfig | None = None, **overrides):
        self.config = dataclasses.replace(config or ToyEnvConfig(), **overrides)
        self.episode_length = self.config.episode_length

    def with_member_values(self, values: dict) -> "ToyEnv":
        return env_with_member_values(self, values, MEMBER_DATA_FIELDS)

    @property
    def observation_size(self) -> int:
        return 9

    @property
    def action_size(self) -> int:
        return self.config.action_size

    @property
    def backend(self) -> str:
        return "jax"

    def _obs(self, s, v_ref, phase, prev_a):
        x, v, th, om = s
        ref = 0.2 * jnp.sin(phase)
        r = jnp.where(self.config.reference_in_observation, 1.0, 0.0)
        return jnp.stack([v_ref / 2.0, v, th, om, r * jnp.sin(phase), r * jnp.cos(phase), r * ref,
                          prev_a[0], prev_a[-1]])

    def reset(self, rng: jax.Array) -> State:
        k1, k2, k3, k4 = jax.random.split(rng, 4)
        lo, hi = self.config.speed_range_mps
        v_ref = jax.random.uniform(k1, (), minval=lo, maxval=hi)
        rsi = self.config.rsi
        phase = jnp.where(rsi, jax.random.uniform(k2, (), maxval=2 * jnp.pi), 0.0)
        th = jnp.where(rsi, 0.2 * jnp.sin(phase) + jax.random.uniform(k3, (), minval=-0.05, maxval=0.05), 0.0)
        v = jax.random.uniform(k4, (), maxval=0.3)
        s = jnp.stack([jnp.float32(0.0), v, th, jnp.float32(0.0)])
        prev_a = jnp.zeros(self.action_size)
        zero = jnp.float32(0.0)
        metrics = {"reward/imitation": zero, "reward/alive": zero, "reward/speed": zero,
                   "reward/torque": zero, "speed_mps": zero, "speed_cmd_mps": v_ref}
        info = {"progress": zero, "v_ref": v_ref, "phase": phase, "s": s, "prev_action": prev_a}
        return State(pipeline_state=None, obs=self._obs(s, v_ref, phase, prev_a), reward=zero, done=zero,
                     metrics=metrics, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        c, dt = self.config, self.config.dt_s
        a = jnp.clip(action, -1.0, 1.0)
        x, v, th, om = state.info["s"]
        force, torque = a[0], a[-1]
        v2 = v + dt * (4.0 * force - 0.5 * v)
        om2 = om + dt * (6.0 * jnp.sin(th) - 2.0 * force - 8.0 * torque - 0.5 * om)
        th2 = th + dt * om2
        x2 = x + dt * v2
        phase = state.info["phase"] + dt * 2 * jnp.pi * (0.5 + 0.5 * state.info["v_ref"])
        ref = 0.2 * jnp.sin(phase)
        p = state.info["progress"]
        w_im = 1.0 - c.imitation_decay_alpha * p
        w_gait = 1.0 + c.imitation_decay_alpha * p
        r_im = 0.8 * jnp.exp(-5.0 * jnp.abs(th2 - ref)) * jnp.where(c.imitation_reward, 1.0, 0.0)
        r_alive = jnp.float32(0.5)
        speed_err = jnp.abs(v2 - state.info["v_ref"])
        r_speed = 0.6 * jnp.exp(-2.0 * speed_err)
        r_torque = 1e-2 * jnp.mean(jnp.abs(a))
        fell = jnp.abs(th2) > 0.8
        reward = w_im * r_im + w_gait * (r_alive + r_speed - r_torque)
        reward = jnp.where(fell, -10.0, reward)
        s2 = jnp.stack([x2, v2, th2, om2])
        info = dict(state.info, s=s2, phase=phase, prev_action=a)
        metrics = {"reward/imitation": r_im, "reward/alive": r_alive, "reward/speed": r_speed,
                   "reward/torque": r_torque, "speed_mps": v2, "speed_cmd_mps": state.info["v_ref"]}
        return state.replace(obs=self._obs(s2, state.info["v_ref"], phase, a), reward=reward,
                             done=fell.astype(jnp.float32), metrics=metrics, info=info)
