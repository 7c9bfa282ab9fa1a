"""Schedules of training progress p in [0, 1] (learning rate, entropy coefficient, environment progress).

Evaluated inside the jitted update from the update counter, so a resumed run continues every schedule from
its saved step. Like Stable-Baselines3, the learning rate and entropy coefficient are constant within an
update and take the progress reached after that update's rollout.
"""

from __future__ import annotations

import jax.numpy as jnp

from mjx_biped.ppo.configs import Schedule


def value(schedule: Schedule, progress):
    """The schedule's value at progress ``progress`` (a float or a jax scalar, clipped to [0, 1])."""
    p = jnp.clip(jnp.asarray(progress, jnp.float32), 0.0, 1.0)
    if schedule.kind == "constant":
        return jnp.asarray(schedule.start, jnp.float32) + 0.0 * p
    if schedule.kind == "linear":
        return jnp.float32(schedule.start) + (jnp.float32(schedule.end) - jnp.float32(schedule.start)) * p
    if schedule.kind == "linear_floor":
        return jnp.maximum(jnp.float32(schedule.start) * (1.0 - p), jnp.float32(schedule.end))
    raise ValueError(f"unknown schedule kind {schedule.kind!r}")


def progress_at(env_steps, total_env_steps: int):
    """Training progress p = env steps so far / total env steps, in float32, clipped to [0, 1]."""
    return jnp.clip(jnp.asarray(env_steps, jnp.float32) / jnp.float32(total_env_steps), 0.0, 1.0)
