"""Environment wrapping and the on-policy rollout (one ``lax.scan`` over ``unroll_length`` steps).

Wrapping: brax's ``VmapWrapper`` and ``EpisodeWrapper`` (step counter, ``info["truncation"]`` at the episode
length, per-episode sums of reward and metrics). brax's ``AutoResetWrapper`` is *not* used: it restores the
state of the very first reset forever (same commanded speed, ramp and RSI phase for an environment for the
whole of training) and keeps the terminated episode's ``info`` (filter state, previous action, phase).
Instead the trainer draws a fresh batch of reset states once per update (one ``reset`` per environment per
update, i.e. 1/unroll_length of the steps) and the rollout replaces an environment that is done *at the start
of the next step* ("lazy" reset). The transition recorded on the done step therefore keeps the episode's
final reward, done flag, truncation flag and per-episode sums.

Before each step the training progress p = (env steps so far) / (total env steps) is written to
``state.info["progress"]`` (float32 per environment) when the environment has that field: the imitation-decay
weights w_imitation = 1 - alpha p and w_gait = 1 + alpha p are computed by the environment from it.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from mjx_biped import _quiet_warp  # noqa: F401  (before brax / mujoco.mjx: silences Warp's probe)
from brax.envs.base import Env, State
from brax.envs.wrappers import training as brax_wrappers


class Transition(NamedTuple):
    """One step of experience, per environment. Stacked by the scan to [T, B, ...]."""
    obs: jax.Array
    raw_action: jax.Array
    log_prob: jax.Array
    value: jax.Array
    reward: jax.Array
    discount: jax.Array      # 1 - done
    truncation: jax.Array    # 1 where the episode ended by the time limit
    reset: jax.Array         # 1 where this step starts a new episode


class TerminationOnlyDone(brax_wrappers.Wrapper):
    """For an environment that truncates its own episodes (sets ``done`` and ``info["truncation"]`` at its
    episode length, as mjx_biped.env.BipedEnv does): pass on ``done`` for terminations only, so that brax's
    EpisodeWrapper, which expects brax's convention (done = termination; the wrapper adds the time limit),
    flags the time limit as a truncation (bootstrapped) and not as a termination."""

    def step(self, state: State, action: jax.Array) -> State:
        s = self.env.step(state, action)
        return s.replace(done=s.done * (1.0 - s.info["truncation"].astype(s.done.dtype)))


def env_truncates_itself(env: Env) -> bool:
    info = jax.eval_shape(env.reset, jax.random.PRNGKey(0)).info
    return "truncation" in info


def wrap_for_training(env: Env, episode_length: int, truncates: bool | None = None) -> Env:
    """brax's VmapWrapper + EpisodeWrapper (no auto-reset: see the module docstring); the episode length
    (control steps) is the EpisodeWrapper's. ``truncates``: whether the env truncates its own episodes (default:
    found out by tracing its reset; pass it when wrapping inside a traced function)."""
    inner = brax_wrappers.VmapWrapper(env)
    if env_truncates_itself(env) if truncates is None else truncates:
        inner = TerminationOnlyDone(inner)
    return brax_wrappers.EpisodeWrapper(inner, episode_length, action_repeat=1)


def tree_where(cond, x, y):
    """Per-environment select over two States of equal structure (leading axis = environments)."""
    def sel(a, b):
        c = jnp.reshape(cond, cond.shape + (1,) * (a.ndim - cond.ndim)) if a.ndim >= cond.ndim else cond
        return jnp.where(c.astype(bool), a, b)
    return jax.tree.map(sel, x, y)


def set_progress(state: State, progress) -> State:
    if "progress" not in state.info:
        return state
    info = dict(state.info)
    info["progress"] = jnp.full(state.done.shape, progress, jnp.float32)
    return state.replace(info=info)


class EpisodeStats(NamedTuple):
    """Sums over the episodes that ended during a rollout (per environment; reduced by the trainer)."""
    count: jax.Array
    reward: jax.Array
    length: jax.Array
    metrics: dict        # name -> sum over ended episodes of (episode sum of the metric / episode length)
    speed_error: jax.Array  # sum over ended episodes of |mean speed - mean commanded speed| (m/s)
    step_metrics: dict   # name -> sum over all steps of the per-step metric (speed_error_mps: |v - v*|)


def unroll(env: Env, nets, normalizer_params, params, state: State, reset_state: State, carry, key,
           progress0, progress_per_step, unroll_length: int, local_rows=None, num_envs_global: int | None = None):
    """Roll the policy for ``unroll_length`` steps. Returns (state, carry, carry0, Transition[T, B], stats).

    ``progress0`` is the progress before the first step and ``progress_per_step`` the progress one step of
    all environments adds (num_envs_global / total_env_steps). The exploration noise of a step is drawn for
    all ``num_envs_global`` environments from one key and ``local_rows`` picks this device's rows, so the
    rollout does not depend on how the environments are split over devices.
    """
    n_local = state.done.shape[0]
    num_envs_global = num_envs_global or n_local
    local_rows = local_rows or (lambda x: x)
    dist = nets.distribution
    metric_names = sorted(state.metrics.keys())
    zeros = jnp.zeros(state.done.shape, jnp.float32)
    stats0 = EpisodeStats(zeros, zeros, zeros, {k: zeros for k in metric_names}, zeros,
                          {k: zeros for k in metric_names + (["speed_error_mps"] if "speed_mps" in metric_names
                                                              and "speed_cmd_mps" in metric_names else [])})
    has_speed = "speed_mps" in metric_names and "speed_cmd_mps" in metric_names

    def body(c, t):
        state, carry, key, stats = c
        was_done = state.done
        state = tree_where(was_done, reset_state, state)
        state = set_progress(state, progress0 + progress_per_step * t.astype(jnp.float32))
        key, k_act = jax.random.split(key)
        carry, dist_params, value = nets.step(normalizer_params, params, carry, state.obs, was_done)
        gauss = dist.create_dist(dist_params)
        eps = local_rows(jax.random.normal(k_act, (num_envs_global,) + gauss.loc.shape[1:]))
        raw = gauss.loc + gauss.scale * eps
        log_prob = dist.log_prob(dist_params, raw)
        action = dist.postprocess(raw)
        nstate = env.step(state, action)
        done = nstate.done.astype(jnp.float32)
        tr = Transition(obs=state.obs, raw_action=raw, log_prob=log_prob, value=value, reward=nstate.reward,
                        discount=1.0 - done, truncation=nstate.info["truncation"].astype(jnp.float32),
                        reset=was_done.astype(jnp.float32))
        em = nstate.info["episode_metrics"]
        length = jnp.maximum(em["length"], 1.0)
        stats = EpisodeStats(
            count=stats.count + done,
            reward=stats.reward + done * em["sum_reward"],
            length=stats.length + done * em["length"],
            metrics={k: stats.metrics[k] + done * em[k] / length for k in metric_names},
            speed_error=stats.speed_error + (done * jnp.abs(em["speed_mps"] - em["speed_cmd_mps"]) / length
                                             if has_speed else 0.0),
            step_metrics={**{k: stats.step_metrics[k] + nstate.metrics[k] for k in metric_names},
                          **({"speed_error_mps": stats.step_metrics["speed_error_mps"] + jnp.abs(
                              nstate.metrics["speed_mps"] - nstate.metrics["speed_cmd_mps"])} if has_speed else {})})
        return (nstate, carry, key, stats), tr

    carry0 = carry
    (state, carry, _, stats), data = jax.lax.scan(
        body, (state, carry, key, stats0), jnp.arange(unroll_length))
    return state, carry, carry0, data, stats
