"""Advantages (brax's GAE) and the clipped PPO loss.

Advantages and value targets are computed once per update, from the values of the behaviour parameters
recorded during the rollout (Stable-Baselines3 / the paper's PPO), with brax's ``compute_gae``. On a
truncated step (time limit, not a fall) brax's rule applies: the truncated transition's own delta is masked,
and the step before it bootstraps from the value of the last observation of the episode.

``advantage="gae"`` uses A_t = vs_t - V_t, the generalised advantage estimate of Schulman et al.
(A_t = delta_t + gamma lambda A_{t+1}). ``advantage="brax"`` uses brax's own PPO choice,
A_t = r_t + gamma vs_{t+1} - V_t (= delta_t + gamma A^GAE_{t+1}); with it and the full batch as one minibatch,
``ppo_loss`` equals brax's ``compute_ppo_loss`` (tests/test_ppo.py).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
from mjx_biped import _quiet_warp  # noqa: F401  (before brax / mujoco.mjx: silences Warp's probe)
from brax.training.agents.ppo import losses as brax_losses


class Batch(NamedTuple):
    """Training data, leading axes [T, B] (time first) for sequences or [N] for shuffled transitions."""
    obs: jax.Array
    raw_action: jax.Array
    log_prob: jax.Array        # behaviour log-probability of raw_action
    advantage: jax.Array
    value_target: jax.Array    # vs, brax's GAE value target
    reset: jax.Array           # 1 where an episode starts at this step (recurrent carry reset)


def compute_advantages(reward, value, bootstrap_value, discount, truncation, *, gamma: float, lam: float,
                       mode: str = "gae", reward_scaling: float = 1.0):
    """Time-major [T, B] inputs. discount = 1 - done; truncation = 1 on time-limit ends. Returns (vs, adv)."""
    truncation = truncation.astype(jnp.float32)
    termination = (1.0 - discount) * (1.0 - truncation)
    vs, adv_brax = brax_losses.compute_gae(truncation=truncation, termination=termination,
                                           rewards=reward * reward_scaling, values=value,
                                           bootstrap_value=bootstrap_value, lambda_=lam, discount=gamma)
    if mode == "brax":
        return vs, adv_brax
    if mode == "gae":
        return vs, jax.lax.stop_gradient(vs - value)
    raise ValueError(f"unknown advantage mode {mode!r}")


def ppo_loss(params, normalizer_params, batch: Batch, carry0, key, *, nets, clip_epsilon: float,
             entropy_coef, vf_coef: float, normalize_advantage: bool = True, axis_name: str | None = None):
    """Clipped-surrogate PPO loss on one minibatch. Returns (loss, metrics).

    Value loss 0.5 * vf_coef * mean((vs - V)^2) and entropy loss -entropy_coef * mean(entropy), as brax.
    For recurrent networks ``batch`` is [T, b] and ``carry0`` the hidden state at the segment start.
    ``axis_name``: the device axis when a minibatch is split over devices; advantages are then normalised with
    the mean and std of the whole (global) minibatch.
    """
    if nets.recurrent:
        dist_params, values = nets.sequence(normalizer_params, params, carry0, batch.obs, batch.reset)
    else:
        dist_params, values = nets.sequence(normalizer_params, params, (), batch.obs, batch.reset)
    dist = nets.distribution
    log_prob = dist.log_prob(dist_params, batch.raw_action)
    adv = batch.advantage
    if normalize_advantage:
        mean = jnp.mean(adv)
        if axis_name is not None:
            mean = jax.lax.pmean(mean, axis_name)
        var = jnp.mean(jnp.square(adv - mean))
        if axis_name is not None:
            var = jax.lax.pmean(var, axis_name)
        adv = (adv - mean) / (jnp.sqrt(var) + 1e-8)
    log_ratio = log_prob - batch.log_prob
    ratio = jnp.exp(log_ratio)
    surrogate = jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - clip_epsilon, 1 + clip_epsilon) * adv)
    policy_loss = -jnp.mean(surrogate)
    v_error = batch.value_target - values
    v_loss = 0.5 * vf_coef * jnp.mean(v_error * v_error)
    entropy = jnp.mean(dist.entropy(dist_params, key))
    entropy_loss = -entropy_coef * entropy
    total = policy_loss + v_loss + entropy_loss
    approx_kl = jnp.mean((ratio - 1.0) - log_ratio)  # Stable-Baselines3's estimator
    clip_fraction = jnp.mean((jnp.abs(ratio - 1.0) > clip_epsilon).astype(jnp.float32))
    return total, {"total_loss": total, "policy_loss": policy_loss, "v_loss": v_loss,
                   "entropy_loss": entropy_loss, "entropy": entropy, "approx_kl": approx_kl,
                   "clip_fraction": clip_fraction}
