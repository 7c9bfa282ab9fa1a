"""Batched, jitted evaluation rollouts: every trial of a demo in one vmapped batch.

``Rollout(env, policy)`` compiles, for one (environment, network architecture) pair:
  reset(keys[B], speed_profile[B, K], ramp[B], terrain_id[B], amplitude[B]) -> State   (vmapped env.reset)
  segment(params, normalizer, state, carry, first[B]) -> (state, carry, records[S, B])  (lax.scan over S steps)
Policy parameters are arguments (not constants), so checkpoints of one architecture share the compiled code.

``run(demo, ...)`` runs the N trials of a demo through a batch of B slots (B = N unless ``batch`` or
``max_batch`` says otherwise; all demos on one environment may share one B, hence one compilation). Each
slot holds one trial; the batch advances segment by segment (``segment_steps`` control steps, one jitted
``lax.scan``). Between segments (Python: progress bar, bookkeeping) a slot whose trial is finished - its time
is up, or (``early_stop``) it fell, or on the noisy planes it fell or passed the goal - is re-filled with the
next pending trial (a masked reset of those slots, same shapes, no recompilation), so no slot idles while
trials wait and a finished trial costs no further steps. There is no Python loop over grid cells and
the trial-to-slot assignment does not change any result: trial i always starts from
``fold_in(PRNGKey(seed), i)`` and the environments of a batch are independent. Steps a trial does not
simulate after finishing repeat its last recorded values, which no metric reads (every metric stops at the
fall, the goal or the time limit).

Recorded per step (after the step): ``x_m``, ``terminated`` (env metrics), ``speed_cmd_mps``, ``phase``
(env info), ``qpos`` (MJX state); index 0 of every trace is the state after the reset. The environment keeps
stepping after a fall (there is no auto-reset); its ``done`` / truncation flags are ignored.
The random key of trial i is ``fold_in(PRNGKey(seed), i)``: results do not depend on batching or padding,
except through float32 round-off, which XLA's batched kernels make batch-size dependent and which walking
dynamics amplify (measured on CPU, trained policy: velocity MSE 0.05694 with 205 slots, 0.05689 with 310).
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_biped.eval import metrics as M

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

        def select(mask, new, old):
            return jax.tree.map(lambda a, b: jnp.where(mask.reshape(mask.shape + (1,) * (a.ndim - 1)), a, b),
                                new, old)

        self._reset = jax.jit(reset)
        self._segment = jax.jit(segment)
        self._select = jax.jit(select)
        self._initial_carry = policy.nets.initial_carry

    def compatible(self, policy) -> bool:
        return policy.arch_key == self.arch_key

    def run(self, demo, policy, *, seed: int = 0, batch: int | None = None, max_batch: int | None = None,
            progress=None, early_stop: bool = True) -> dict:
        """All trials of ``demo`` through a batch of ``B`` slots (see the module doc). Returns host traces
        ``{name: [N, T + 1, ...]}`` for ``ALWAYS_KEPT + demo.keep``, and ``wall_s`` (compilation included),
        ``batch`` (B), ``segments``, ``env_steps`` (control steps simulated, all slots, idle ones included)
        and ``trial_steps`` (steps that went into some trial's trace)."""
        if not self.compatible(policy):
            raise ValueError("this Rollout was compiled for another network architecture")
        env = self.env
        T = demo.n_steps(env.config.ctrl_dt_s)
        N = demo.size
        S = self.segment_steps
        keep = tuple(dict.fromkeys(ALWAYS_KEPT + tuple(demo.keep)))
        bad = set(keep) - set(RECORD)
        if bad:
            raise ValueError(f"demo {demo.name!r} asks for unknown traces {sorted(bad)}; known: {RECORD}")
        if max_batch is not None and max_batch < 1:
            raise ValueError(f"max_batch={max_batch} must be >= 1")
        B = int(batch or min(N, max_batch or N))
        if B < 1:
            raise ValueError(f"batch={batch} must be >= 1")
        params = demo.reset_params(env.config.command_knots)
        base = jax.random.PRNGKey(seed)
        t_start = time.perf_counter()

        out = None
        slot_trial = np.full(B, -1)
        slot_t = np.zeros(B, np.int64)
        pending = list(range(N))[::-1]                      # pop() takes the lowest index first
        finished = np.zeros(N, bool)
        x0 = np.zeros(N)
        trial_steps = segments = 0
        if progress is not None:
            progress.reset(total=N * T)

        def reset_slots(slots, state, first):
            """Give the next pending trials to ``slots``; returns (state, first)."""
            nonlocal out
            trials = np.array([pending.pop() for _ in range(min(len(slots), len(pending)))], np.int64)
            slots = np.asarray(slots)[:trials.size]
            idx = np.zeros(B, np.int64) if state is None else np.full(B, -1)
            if state is None:                            # first fill: empty slots run a copy of trial 0
                idx[:] = trials[0]
            idx[slots] = trials
            src = np.where(idx < 0, trials[0] if trials.size else 0, idx)
            keys = jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.asarray(src))
            fresh = self._reset(keys, *(jnp.asarray(params[k][src]) for k in
                                        ("speed_profile_mps", "ramp_rad", "terrain_id", "terrain_amplitude_m")))
            mask = np.zeros(B, bool)
            mask[slots] = True
            state = fresh if state is None else self._select(jnp.asarray(mask), fresh, state)
            rec0 = _host(record(fresh), keep)
            if out is None:
                out = {k: np.zeros((N, T + 1) + v.shape[1:], np.float32) for k, v in rec0.items()}
            for k, v in rec0.items():
                out[k][trials, 0] = v[slots]
            x0[trials] = rec0["x_m"][slots]
            slot_trial[slots] = trials
            slot_t[slots] = 0
            first = np.where(mask, 1.0, first)
            return state, first

        state, first = reset_slots(np.arange(min(B, N)), None, np.zeros(B, np.float32))
        carry = self._initial_carry(B)
        while (slot_trial >= 0).any():
            state, carry, r = self._segment(policy.params, policy.normalizer, state, carry,
                                            jnp.asarray(first, jnp.float32))
            segments += 1
            first = np.zeros(B, np.float32)
            r = {k: np.swapaxes(v, 0, 1) for k, v in _host(r, keep).items()}      # [B, S, ...]
            act = np.flatnonzero(slot_trial >= 0)
            rows = slot_trial[act]
            cols = slot_t[act, None] + 1 + np.arange(S)[None]                    # [A, S]
            valid = cols <= T
            rr, cc = np.broadcast_to(rows[:, None], cols.shape)[valid], cols[valid]
            for k in keep:
                out[k][rr, cc] = r[k][act][valid]
            n_new = valid.sum(axis=1)
            trial_steps += int(n_new.sum())
            slot_t[act] += n_new
            # finished = fallen, or (noisy planes) fallen or past the goal: the metrics' own definitions applied
            # to this segment's traces, with the trial's start position prepended
            seg_x = np.concatenate([x0[rows, None], np.where(valid, r["x_m"][act], x0[rows, None])], axis=1)
            seg_t = np.concatenate([np.zeros((rows.size, 1)), np.where(valid, r["terminated"][act], 0.0)], axis=1)
            if demo.stop_on_goal:
                finished[rows] |= M.done_for_goal(seg_x, seg_t, M.GOAL_M)
            else:
                finished[rows] |= M.fall_step(seg_t) <= S
            over = slot_t[act] >= T
            stop = over | (early_stop & finished[rows])
            done_slots, done_trials = act[stop], rows[stop]
            for s_, tr in zip(done_slots, done_trials):                         # hold the last values
                t = slot_t[s_]
                if t < T:
                    for k in keep:
                        out[k][tr, t + 1:] = out[k][tr, t]
            if progress is not None:
                progress.update(int(n_new.sum()) + int((T - slot_t[done_slots]).sum()))
            slot_trial[done_slots] = -1
            if done_slots.size and pending:
                state, first = reset_slots(done_slots, state, first)
        res = {k: v.astype(np.float64) if v.dtype == np.float32 else v for k, v in (out or {}).items()}
        res.update(wall_s=time.perf_counter() - t_start, batch=B, segments=segments, env_steps=segments * S * B,
                   trial_steps=trial_steps)
        return res


def record(state) -> dict:
    return {"x_m": state.metrics["x_m"], "terminated": state.metrics["terminated"],
            "speed_cmd_mps": state.info["speed_cmd_mps"], "phase": state.info["phase"],
            "qpos": state.pipeline_state.qpos}


def _host(recs, keep) -> dict[str, np.ndarray]:
    got = jax.device_get({k: recs[k] for k in keep})
    return {k: np.asarray(v, dtype=np.float64 if v.dtype != np.int32 else v.dtype) for k, v in got.items()}
