"""Batched, jitted evaluation rollouts: every trial of a demo in one vmapped batch.

``Rollout(env, policy)`` compiles two functions for a (environment, network architecture) pair:
  reset(keys[B], speed_profile[B, K], ramp[B], terrain_id[B], amplitude[B]) -> State   (vmapped env.reset)
  segment(params, normalizer, state, carry, first[B]) -> (state, carry, records[S, B])  (lax.scan over S steps)
Policy parameters are arguments (not constants), so checkpoints of one architecture share the compiled code.

``run(demo, ...)`` resets all N trials of a demo at once (padded to ``batch`` with copies of the last trial;
padding is dropped afterwards) and advances them segment by segment; between segments (Python) it updates
the progress bar and stops early when every trial is finished (fallen, or for the noisy planes fallen or past
the goal) - the steps not simulated then repeat the last recorded values, which no metric reads (every metric
stops at the fall or the goal). There is no Python loop over grid cells; when N > ``max_batch`` the trials are
split into equal chunks of ``max_batch`` (the last one padded), each one batched rollout.

Recorded per step (after the step): ``x_m``, ``terminated`` (env metrics), ``speed_cmd_mps``, ``phase``
(env info), ``qpos`` (MJX state); index 0 of every trace is the state after the reset. The environment keeps
stepping after a fall (there is no auto-reset); its ``done`` / truncation flags are ignored.
The random key of trial i is ``fold_in(PRNGKey(seed), i)``: results do not depend on batching or padding.
"""

from __future__ import annotations

import math
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

RECORD = ("x_m", "terminated", "speed_cmd_mps", "phase", "qpos")
ALWAYS_KEPT = ("x_m", "terminated", "speed_cmd_mps")
SEGMENT_STEPS = 100


class Rollout:
    def __init__(self, env, policy, segment_steps: int = SEGMENT_STEPS):
        if segment_steps < 1:
            raise ValueError(f"segment_steps={segment_steps} must be >= 1")
        if env.action_size != policy.nets.action_size:
            raise ValueError(f"the policy outputs {policy.nets.action_size} actions, the environment takes "
                             f"{env.action_size} (torso_actuation={env.config.torso_actuation!r})")
        if env.observation_size != policy.nets.observation_size:
            raise ValueError(f"the policy reads {policy.nets.observation_size} observations, the environment "
                             f"gives {env.observation_size}")
        self.env = env
        self.segment_steps = int(segment_steps)
        self.arch_key = policy.arch_key
        apply = policy.apply_fn()
        step = jax.vmap(env.step)

        def reset(keys, speed_profile, ramp, terrain_id, amplitude):
            return jax.vmap(lambda k, s, r, t, a: env.reset(k, speed_profile_mps=s, ramp_rad=r, terrain_id=t,
                                                            terrain_amplitude_m=a))(
                keys, speed_profile, ramp, terrain_id, amplitude)

        def segment(params, norm, state, carry, first):
            def body(c, _):
                state, carry, reset_flag = c
                carry, action = apply(norm, params, carry, state.obs, reset_flag)
                state = step(state, action)
                rec = record(state)
                return (state, carry, jnp.zeros_like(reset_flag)), rec
            (state, carry, _), recs = jax.lax.scan(body, (state, carry, first), None, length=self.segment_steps)
            return state, carry, recs

        self._reset = jax.jit(reset)
        self._segment = jax.jit(segment)
        self._initial_carry = policy.nets.initial_carry

    def compatible(self, policy) -> bool:
        return policy.arch_key == self.arch_key

    def run(self, demo, policy, *, seed: int = 0, batch: int | None = None, max_batch: int | None = None,
            progress=None, early_stop: bool = True) -> dict[str, np.ndarray]:
        """All trials of ``demo``: host traces ``{name: [N, T + 1, ...]}`` for ``ALWAYS_KEPT + demo.keep``,
        plus ``wall_s`` (float, compilation included), ``simulated_steps`` (int, per trial)."""
        if not self.compatible(policy):
            raise ValueError("this Rollout was compiled for another network architecture")
        env = self.env
        dt = env.config.ctrl_dt_s
        T = demo.n_steps(dt)
        N = demo.size
        keep = tuple(dict.fromkeys(ALWAYS_KEPT + tuple(demo.keep)))
        bad = set(keep) - set(RECORD)
        if bad:
            raise ValueError(f"demo {demo.name!r} asks for unknown traces {sorted(bad)}; known: {RECORD}")
        params = demo.reset_params(env.config.command_knots)
        chunk = min(N, max_batch or N)
        n_chunks = math.ceil(N / chunk)
        B = int(batch or chunk)
        if B < chunk:
            raise ValueError(f"batch={B} is smaller than the chunk of {chunk} trials (max_batch={max_batch})")
        base = jax.random.PRNGKey(seed)
        out = {k: [] for k in keep}
        simulated = []
        t0 = time.perf_counter()
        n_seg = math.ceil(T / self.segment_steps)
        if progress is not None:
            progress.reset(total=n_chunks * n_seg)
        for c in range(n_chunks):
            idx = np.arange(c * chunk, min((c + 1) * chunk, N))
            pad = np.concatenate([idx, np.full(B - idx.size, idx[-1])])
            keys = jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.asarray(pad))
            state = self._reset(keys, *(jnp.asarray(params[k][pad]) for k in
                                        ("speed_profile_mps", "ramp_rad", "terrain_id", "terrain_amplitude_m")))
            carry = self._initial_carry(B)
            first = jnp.ones((B,), jnp.float32)
            recs = {k: [v[:, None]] for k, v in _host(record(state), keep).items()}
            steps = 0
            for s in range(n_seg):
                state, carry, r = self._segment(policy.params, policy.normalizer, state, carry, first)
                first = jnp.zeros((B,), jnp.float32)
                for k, v in _host(r, keep).items():
                    recs[k].append(np.swapaxes(v, 0, 1))
                steps += self.segment_steps
                if progress is not None:
                    progress.update(1)
                if early_stop and steps < T:
                    x = np.concatenate(recs["x_m"], axis=1)
                    term = np.concatenate(recs["terminated"], axis=1)
                    if demo.finished(x[:idx.size], term[:idx.size]).all():
                        if progress is not None:
                            progress.update(n_seg - s - 1)
                        break
            simulated.append(min(steps, T))
            for k in keep:
                v = np.concatenate(recs[k], axis=1)[:idx.size, :T + 1]
                if v.shape[1] < T + 1:                                  # early stop: hold the last values
                    v = np.concatenate([v, np.repeat(v[:, -1:], T + 1 - v.shape[1], axis=1)], axis=1)
                out[k].append(v)
        res = {k: np.concatenate(v, axis=0) for k, v in out.items()}
        res["wall_s"] = time.perf_counter() - t0
        res["simulated_steps"] = int(max(simulated))
        res["batch"] = B
        return res


def record(state) -> dict:
    return {"x_m": state.metrics["x_m"], "terminated": state.metrics["terminated"],
            "speed_cmd_mps": state.info["speed_cmd_mps"], "phase": state.info["phase"],
            "qpos": state.pipeline_state.qpos}


def _host(recs, keep) -> dict[str, np.ndarray]:
    got = jax.device_get({k: recs[k] for k in keep})
    return {k: np.asarray(v, dtype=np.float64 if v.dtype != np.int32 else v.dtype) for k, v in got.items()}
