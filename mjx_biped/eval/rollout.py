"""Batched, jitted evaluation rollouts: every trial of a demo in one vmapped batch.

``Rollout(env, policy)`` compiles, for one (environment, network architecture) pair:
  reset(keys[B], speed_profile[B, K], ramp[B], terrain_id[B], amplitude[B]) -> State   (vmapped env.reset)
  segment(params, normalizer, state, carry, first[B]) -> (state, carry, records[S, B])  (lax.scan over S steps)
Policy parameters are arguments (not constants), so checkpoints of one architecture share the compiled code.

Several policies in one pool (``run_many(demos, [policy, ...], values=...)``): checkpoints of one architecture
whose environments differ at most in member-data fields (``mjx_biped.env.config.MEMBER_DATA_FIELDS``, e.g. the
reference switch of ``noref``, RSI of ``norsi``) run as one batch: every (policy, trial) is a trial of the pool,
a slot's policy index picks its parameters (every policy's action is computed for every slot and the slot's
one selected: a small MLP costs little beside the physics) and its environment numbers (``values``, per
policy). Trial i of a policy starts from the key it has alone, so each policy's traces are those of evaluating
it alone, up to the batch-size round-off noted below.

``run_many(demos, ...)`` runs the N trials of one or several demos on this environment (each trial with its
demo's horizon and stop rule) through one pool of B slots (B = N unless ``batch`` or ``max_batch`` says
otherwise; all demos on one environment may share one B, hence one compilation); ``run(demo)`` is the case of
one demo. Each slot holds one trial; the batch advances segment by segment (``segment_steps`` control
steps, one compiled ``lax.scan``). Between segments (Python: progress bar, bookkeeping) a slot whose trial
is finished - its time is up, or (``early_stop``) it fell, or on the noisy planes it fell or passed the goal -
is re-filled with the next pending trial (a masked reset of those slots, same shapes, no recompilation), so
no slot idles while trials wait and a finished trial costs no further steps. There is no Python loop over
grid cells and the trial-to-slot assignment does not change any result: trial i always starts from
``fold_in(PRNGKey(seed), i)`` and the environments of a batch are independent. Steps a trial does not
simulate after finishing repeat its last recorded values, which no metric reads (every metric stops at the
fall, the goal or the time limit).

Shrinking (``shrink=True``; what ``eval.py`` does on a GPU): once no trial is pending, finished trials' slots
would idle to the end of the slowest trial. So between segments, once the running slots fit the next size of
``shrink_ladder(B)`` (sizes falling by 1.5x, down to 576), they are gathered (``_take``) into a batch of that
size. Every size's segment and gather start compiling at once, on background threads (XLA compiles without
holding the GIL), beside the first size's. On a GPU a control step of a small batch costs about half of a large
one's, so shrinking shortens the grid (docs/performance.md). A gather moves whole environments, so it changes no
result beyond the batch-size round-off noted below.

Recorded per step (after the step): ``x_m``, ``terminated`` (env metrics), ``speed_cmd_mps``, ``phase``,
``termination_cause`` (env info), ``qpos`` (MJX state); index 0 of every trace is the state after the reset. The
environment keeps stepping after a fall (there is no auto-reset); its ``done`` / truncation flags are ignored.
The random key of trial i is ``fold_in(PRNGKey(seed), i)``: results do not depend on batching or padding,
except through float32 round-off, which XLA's batched kernels make batch-size dependent and which walking
dynamics amplify (in the fourth digit of a velocity MSE: docs/performance.md).
"""

from __future__ import annotations

import dataclasses
import os
import time
from concurrent.futures import ThreadPoolExecutor

import jax
import jax.numpy as jnp
import numpy as np

from mjx_biped.eval import metrics as M

RECORD = ("x_m", "terminated", "speed_cmd_mps", "phase", "termination_cause", "qpos")
RESET_KEYS = ("speed_profile_mps", "ramp_rad", "terrain_id", "terrain_amplitude_m")
ALWAYS_KEPT = ("x_m", "terminated", "speed_cmd_mps")
SEGMENT_STEPS = 100
SHRINK_MIN_BATCH = 512          # below this a GPU step costs no less (docs/performance.md): not worth a size
SHRINK_MULTIPLE = 64
COMPILE_THREADS = max(2, min(8, os.cpu_count() or 2))   # a shrinking ladder's sizes compile in parallel
SHRINK_FACTOR = 1.5             # sizes fall by this factor: idle slots against one compilation per size


class Rollout:
    def __init__(self, env, policy, segment_steps: int = SEGMENT_STEPS, varying=()):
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
        self.varying = tuple(varying)      # environment fields that may differ between a pool's policies
        scan = policy_scan(env, policy, self.segment_steps, record)
        scan_many = policy_scan_many(env, policy, self.segment_steps, record)

        def reset(keys, speed_profile, ramp, terrain_id, amplitude, values):
            # values: the slots' environment numbers ({} with one policy)
            return jax.vmap(lambda k, s, r, t, a, v: (env.with_member_values(v) if v else env).reset(
                k, speed_profile_mps=s, ramp_rad=r, terrain_id=t, terrain_amplitude_m=a))(
                keys, speed_profile, ramp, terrain_id, amplitude, values)

        def segment(params, norm, state, carry, first):
            (state, carry, _), recs = scan(params, norm, state, carry, first)
            return state, carry, recs

        def segment_many(params, norm, values, pol, state, carry, first):
            (state, carry, _), recs = scan_many(params, norm, values, pol, state, carry, first)
            return state, carry, recs

        def select(mask, new, old):
            return jax.tree.map(lambda a, b: jnp.where(mask.reshape(mask.shape + (1,) * (a.ndim - 1)), a, b),
                                new, old)

        self._reset = jax.jit(reset)
        self._segment = jax.jit(segment)
        self._segment_many = jax.jit(segment_many)
        self._select = jax.jit(select)
        self._take = jax.jit(lambda tree, idx: jax.tree.map(lambda a: a[idx], tree))
        self._initial_carry = policy.nets.initial_carry
        self._compiled = {}       # ("segment", batch size, policies) -> Future of its compiled segment;
                                  # (from size, to size) -> of the gather
        self._executor = None

    def compatible(self, policy) -> bool:
        return policy.arch_key == self.arch_key

    # ------------------------------------------------------------------ compiled code by batch size
    def _abstract(self, state, carry, b):
        """Shapes and dtypes of (state, carry) gathered to ``b`` slots (what ``_take`` would return)."""
        return jax.eval_shape(self._take, (state, carry), jax.ShapeDtypeStruct((b,), jnp.int32))

    def _compile_async(self, pargs, like, ladder):
        """Start compiling, on background threads, the segment for each batch size of ``ladder`` and the
        gather from each size to the next (XLA compiles without holding the GIL, so the compilations overlap
        each other and the running batch). ``pargs``: the policy arguments (``_policy_args``);
        ``like`` = (state, carry) of any batch size, for shapes."""
        for i, b in enumerate(ladder):
            tree = self._abstract(*like, b)
            key = ("segment", b, _n_policies(pargs))
            if key not in self._compiled:
                first = jax.ShapeDtypeStruct((b,), jnp.float32)
                if len(pargs) == 2:
                    lower = lambda tree=tree, first=first: self._segment.lower(*pargs, *tree, first).compile()
                else:
                    pol = jax.ShapeDtypeStruct((b,), jnp.int32)
                    lower = lambda tree=tree, first=first, pol=pol: self._segment_many.lower(
                        *pargs[:3], pol, *tree, first).compile()
                self._compiled[key] = self._pool().submit(lower)
            if i + 1 < len(ladder) and (b, ladder[i + 1]) not in self._compiled:
                idx = jax.ShapeDtypeStruct((ladder[i + 1],), jnp.int32)
                self._compiled[b, ladder[i + 1]] = self._pool().submit(
                    lambda tree=tree, idx=idx: self._take.lower(tree, idx).compile())

    def _pool(self):
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=COMPILE_THREADS, thread_name_prefix="compile")
        return self._executor

    def _run_segment(self, pargs, slot_pol, state, carry, first):
        b = int(first.shape[0])
        key = ("segment", b, _n_policies(pargs))
        if key not in self._compiled:
            self._compile_async(pargs, (state, carry), (b,))
        if len(pargs) == 2:
            return self._compiled[key].result()(*pargs, state, carry, first)
        return self._compiled[key].result()(*pargs[:3], jnp.asarray(slot_pol, jnp.int32), state, carry, first)

    # ------------------------------------------------------------------ running demos
    def run(self, demo, policy, **kw) -> dict:
        """All trials of one demo; see ``run_many``."""
        return self.run_many([demo], policy, **kw)[demo.name]

    def run_many(self, demos, policy, *, seed: int = 0, batch: int | None = None, max_batch: int | None = None,
                 progress=None, early_stop: bool = True, shrink: bool = False,
                 min_batch: int = SHRINK_MIN_BATCH, values: dict | None = None):
        """All trials of ``demos`` (one or several demos on this environment, each with its own horizon and
        stop rule) through one pool of ``B`` slots (see the module doc); trial i of a demo starts from
        ``fold_in(PRNGKey(seed), i)`` whichever demos share the pool. ``B`` = the number of trials unless
        ``batch`` or ``max_batch`` says otherwise. ``shrink``: once no trial is pending, the batch is
        gathered down the ladder ``shrink_ladder(B, min_batch)`` as trials finish (each size compiled once,
        on background threads).

        Returns ``{demo name: traces}``, traces ``{name: [N, T + 1, ...]}`` for ``ALWAYS_KEPT + demo.keep``
        (T the demo's own steps) and ``trial_steps`` (steps that went into this demo's traces), plus the
        pool's ``wall_s`` (compilation included), ``host_s`` (of it, the bookkeeping between segments, while
        the device waits), ``batch`` (the initial B), ``batches`` (every size used),
        ``segments``, ``segment_log`` (per segment: batch size, running slots, seconds from dispatch to its
        records on the host), ``env_steps`` (control steps simulated, all slots, idle ones included) and
        ``demos`` (the names sharing the pool).

        ``policy`` a list of P policies (one architecture): every policy runs every trial in the one pool,
        ``values`` ``{field: [P, ...]}`` their environments' ``varying`` fields; returns a list of P such
        dicts, in order."""
        many, n_policies, pargs, values = self._policy_inputs(policy, values)
        demos, keep = _checked_demos(demos, max_batch)
        trials = _plan_trials(demos, keep, n_policies, self.env.config, values)
        B = _initial_batch(trials.n, batch, max_batch)
        ladder = list(shrink_ladder(B, min_batch) if shrink else (B,))
        base = jax.random.PRNGKey(seed)
        t_start = time.perf_counter()

        pool = _Pool(trials, B)
        if progress is not None:
            progress.reset(total=trials.total_steps)
        state, first = self._refill(pool, np.arange(min(B, trials.n)), None, np.zeros(B, np.float32), base)
        carry = self._initial_carry(B)
        if shrink:                                  # every size compiles in parallel, from the start
            self._compile_async(pargs, (state, carry), ladder)
        while pool.running():
            t_seg = time.perf_counter()
            state, carry, recs = self._run_segment(pargs, pool.slot_policies(), state, carry,
                                                   jnp.asarray(first, jnp.float32))
            first = np.zeros(pool.batch, np.float32)
            recs = {k: np.swapaxes(v, 0, 1) for k, v in _host(recs, keep).items()}      # [B, S, ...]
            t_host = time.perf_counter()                 # from here to the next dispatch the device idles
            freed, n_progress = pool.advance(recs, self.segment_steps, early_stop, t_host - t_seg)
            if progress is not None:
                progress.update(n_progress)
            if freed.size and pool.pending:
                state, first = self._refill(pool, freed, state, first, base)
            state, carry, first = self._shrink(pool, ladder, state, carry, first)
            pool.host_s += time.perf_counter() - t_host
        res = pool.results(time.perf_counter() - t_start)
        return res if many else res[0]

    def _policy_inputs(self, policy, values):
        """Check ``run_many``'s policies (one, or a list of one architecture) against this Rollout and their
        environment ``values``; returns (many, P, the segment's policy arguments, values as a dict)."""
        many = isinstance(policy, (list, tuple))
        policies = list(policy) if many else [policy]
        if not policies or not all(self.compatible(p) for p in policies):
            raise ValueError("this Rollout was compiled for another network architecture")
        values = dict(values or {})
        if set(values) != set(self.varying if many else ()):
            raise ValueError(f"values for {sorted(values)}, expected the Rollout's varying fields "
                             f"{sorted(self.varying) if many else []}")
        P = len(policies)
        if any(np.shape(v)[0] != P for v in values.values()):
            raise ValueError(f"values {({k: np.shape(v) for k, v in values.items()})}: expected {P} rows")
        pargs = _policy_args(policies, values) if many else (policy.params, policy.normalizer)
        return many, P, pargs, values

    def _refill(self, pool, slots, state, first, base):
        """Reset ``slots`` to the next pending trials (a masked reset of the whole batch; ``state`` None: the
        first fill, whose spare slots copy the first trial) and record their step 0; returns (state, first)."""
        trials, slots, src, mask = pool.assign(slots, first_fill=state is None)
        t = pool.trials
        keys = jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.asarray(t.index[src]))
        slot_values = {k: jnp.asarray(np.asarray(v)[t.policy[src]]) for k, v in t.values.items()}
        fresh = self._reset(keys, *(jnp.asarray(t.reset_params[k][src]) for k in RESET_KEYS), slot_values)
        state = fresh if state is None else self._select(jnp.asarray(mask), fresh, state)
        pool.start(trials, slots, _host(record(fresh), t.keep))
        return state, np.where(mask, 1.0, first)

    def _shrink(self, pool, ladder, state, carry, first):
        """Once no trial is pending and the running slots fit the next size of ``ladder``, gather them (the
        compiled ``_take``) into a batch of that size; returns (state, carry, first) of the batch."""
        at = ladder.index(pool.batch)
        size = ladder[at + 1] if at + 1 < len(ladder) else 0
        if pool.pending or not 0 < pool.n_running() <= size:
            return state, carry, first
        gather = self._compiled[pool.batch, size]
        idx = pool.gather(size)
        state, carry = gather.result()((state, carry), jnp.asarray(idx, jnp.int32))
        return state, carry, first[idx]


@dataclasses.dataclass(frozen=True, eq=False)
class _Trials:
    """The trials of one ``run_many`` pool, as tables over global trials: policy p's trial i of demo j is
    global trial p * n + offset[j] + i (n = the demos' trials); run p * len(demos) + j indexes the outputs."""
    demos: list
    keep: tuple                 # traces recorded: every demo's ``ALWAYS_KEPT + demo.keep``
    steps: list                 # each demo's control steps
    n_policies: int
    values: dict                # the policies' environment numbers ``{field: [P, ...]}``
    policy: np.ndarray          # [N] each trial's policy
    run: np.ndarray             # [N] its run
    index: np.ndarray           # [N] its index in its demo (its key: fold_in(PRNGKey(seed), index))
    horizon: np.ndarray         # [N] its demo's control steps
    stops_on_goal: np.ndarray   # [N] whether its demo stops at the goal
    reset_params: dict          # RESET_KEYS -> [N, ...] its reset arguments
    run_demo: list              # [runs] each run's demo

    @property
    def n(self) -> int:
        """The number of trials N (every policy's)."""
        return self.policy.size

    @property
    def total_steps(self) -> int:
        """Control steps of every trial's whole horizon (the progress bar's total)."""
        return int(np.dot([d.size for d in self.demos], self.steps)) * self.n_policies


def _checked_demos(demos, max_batch):
    """``run_many``'s demos as a list (distinct, asking for known traces) and the traces they keep; checks
    ``max_batch``."""
    demos = list(demos)
    names = [d.name for d in demos]
    if not demos or len(set(names)) != len(names):
        raise ValueError(f"run_many needs distinct demos, got {names}")
    keep = tuple(dict.fromkeys(ALWAYS_KEPT + tuple(k for d in demos for k in d.keep)))
    bad = set(keep) - set(RECORD)
    if bad:
        raise ValueError(f"demos {names} ask for unknown traces {sorted(bad)}; known: {RECORD}")
    if max_batch is not None and max_batch < 1:
        raise ValueError(f"max_batch={max_batch} must be >= 1")
    return demos, keep


def _plan_trials(demos, keep, n_policies, env_config, values) -> _Trials:
    """The trial tables of ``n_policies`` policies each running every trial of ``demos``."""
    P = n_policies
    steps = [d.n_steps(env_config.ctrl_dt_s) for d in demos]
    sizes = [d.size for d in demos]
    n = int(sum(sizes))
    t_pol = np.repeat(np.arange(P), n)
    t_demo = np.tile(np.repeat(np.arange(len(demos)), sizes), P)
    params = [d.reset_params(env_config.command.knots) for d in demos]
    return _Trials(
        demos=demos, keep=keep, steps=steps, n_policies=P, values=values, policy=t_pol,
        run=t_pol * len(demos) + t_demo,
        index=np.tile(np.concatenate([np.arange(k) for k in sizes]), P),
        horizon=np.tile(np.repeat(steps, sizes), P),
        stops_on_goal=np.tile(np.repeat([d.stop_on_goal for d in demos], sizes), P),
        reset_params={k: np.tile(np.concatenate([p[k] for p in params]), (P,) + (1,) * (params[0][k].ndim - 1))
                      for k in RESET_KEYS},
        run_demo=[j for _ in range(P) for j in range(len(demos))])


def _initial_batch(n_trials, batch, max_batch) -> int:
    """The pool's first batch size B: ``batch``, else every trial (at most ``max_batch``)."""
    B = int(batch or min(n_trials, max_batch or n_trials))
    if B < 1:
        raise ValueError(f"batch={batch} must be >= 1")
    return B


class _Pool:
    """The host bookkeeping of one ``run_many`` pool between segments: which trial each slot runs and how many
    of its steps are recorded, the pending and finished trials, the traces written so far and the counters
    that ``run_many`` returns."""

    def __init__(self, trials: _Trials, batch: int):
        self.trials = trials
        self.batch = batch
        self.slot_trial = np.full(batch, -1)                  # -1: idle
        self.slot_t = np.zeros(batch, np.int64)
        self.pending = list(range(trials.n))[::-1]           # pop() takes the lowest index first
        self.finished = np.zeros(trials.n, bool)
        self.x0 = np.zeros(trials.n)                          # each trial's start position
        n_runs = trials.n_policies * len(trials.demos)
        self.traces = [None] * n_runs
        self.trial_steps = np.zeros(n_runs, np.int64)
        self.segments = self.env_steps = 0
        self.host_s = 0.0
        self.used = [batch]
        self.segment_log = []

    def running(self) -> bool:
        """Whether any slot still runs a trial."""
        return bool((self.slot_trial >= 0).any())

    def n_running(self) -> int:
        """The number of slots running a trial."""
        return int((self.slot_trial >= 0).sum())

    def slot_policies(self) -> np.ndarray:
        """Each slot's policy index (idle slots: the first trial's)."""
        return self.trials.policy[np.maximum(self.slot_trial, 0)]

    def assign(self, slots, first_fill: bool):
        """Pop the next pending trials for ``slots``; returns (trials, the slots they take, the trial each slot
        of the batch resets from, mask of the slots taken). The masked reset computes every slot: the others
        reset from the first trial (first fill: they copy it) and keep their state."""
        pending = self.pending
        trials = np.array([pending.pop() for _ in range(min(len(slots), len(pending)))], np.int64)
        slots = np.asarray(slots)[:trials.size]
        idx = np.full(self.batch, trials[0] if first_fill else -1, np.int64)
        idx[slots] = trials
        src = np.where(idx < 0, trials[0] if trials.size else 0, idx)
        mask = np.zeros(self.batch, bool)
        mask[slots] = True
        return trials, slots, src, mask

    def start(self, trials, slots, rec0):
        """Record step 0 (``rec0``: the batch's records after the reset) of ``trials``, just reset in ``slots``."""
        self._allocate(rec0)
        self._write(trials, np.zeros(trials.size, np.int64), {k: v[slots] for k, v in rec0.items()})
        self.x0[trials] = rec0["x_m"][slots]
        self.slot_trial[slots] = trials
        self.slot_t[slots] = 0

    def advance(self, recs, steps: int, early_stop: bool, seconds: float):
        """Book one segment of ``steps`` control steps (``recs`` [B, steps, ...] on the host, ``seconds`` from
        its dispatch to them): write the running trials' traces, mark those that fell or passed the goal, and
        free the slots of the trials that are over; returns (the freed slots, steps of progress)."""
        t = self.trials
        self.segments += 1
        self.env_steps += steps * self.batch
        act = np.flatnonzero(self.slot_trial >= 0)
        self.segment_log.append((self.batch, act.size, seconds))
        rows = self.slot_trial[act]
        valid, n_new = self._write_segment(act, rows, recs, steps)
        self._mark_finished(act, rows, valid, recs, steps)
        over = self.slot_t[act] >= t.horizon[rows]
        stop = over | (early_stop & self.finished[rows])
        done_slots, done_trials = act[stop], rows[stop]
        self._hold_last_values(done_slots, done_trials)
        n_progress = int(n_new.sum()) + int((t.horizon[done_trials] - self.slot_t[done_slots]).sum())
        self.slot_trial[done_slots] = -1
        return done_slots, n_progress

    def gather(self, size: int) -> np.ndarray:
        """Move the running slots to the front of a batch of ``size`` (padded with copies of the first running
        slot, idle); returns the gather's indices into the current batch."""
        live = np.flatnonzero(self.slot_trial >= 0)
        idx = np.concatenate([live, np.full(size - live.size, live[0])])
        self.slot_trial = np.concatenate([self.slot_trial[live], np.full(size - live.size, -1)])
        self.slot_t = self.slot_t[idx]
        self.batch = size
        self.used.append(size)
        return idx

    def results(self, wall_s: float) -> list[dict]:
        """Per policy, ``{demo name: traces}`` with the pool's counters (``run_many``'s return)."""
        t = self.trials
        names = tuple(d.name for d in t.demos)
        res = [{} for _ in range(t.n_policies)]
        for r, j in enumerate(t.run_demo):
            tr = {k: v.astype(np.float64) if v.dtype == np.float32 else v for k, v in (self.traces[r] or {}).items()}
            tr.update(wall_s=wall_s, host_s=self.host_s, batch=self.used[0], batches=tuple(self.used),
                      segments=self.segments, segment_log=tuple(self.segment_log), env_steps=self.env_steps,
                      trial_steps=int(self.trial_steps[r]), demos=names, policies=t.n_policies)
            res[r // len(t.demos)][t.demos[j].name] = tr
        return res

    def _allocate(self, rec0):
        """Each run's traces, zeros of its demo's length (shapes from ``rec0``), on the first fill."""
        t = self.trials
        for r, j in enumerate(t.run_demo):
            if self.traces[r] is None:
                d = t.demos[j]
                kept = dict.fromkeys(ALWAYS_KEPT + tuple(d.keep))
                self.traces[r] = {k: np.zeros((d.size, t.steps[j] + 1) + rec0[k].shape[1:], np.float32)
                                  for k in kept}

    def _write(self, trials, cols, recs):
        """Write ``recs[k][i]`` at (trial ``trials[i]``, step ``cols[i]``) of the owning run's traces."""
        t = self.trials
        for j in np.unique(t.run[trials]):
            sel = t.run[trials] == j
            for k in t.keep:
                if k in self.traces[j]:
                    self.traces[j][k][t.index[trials[sel]], cols[sel]] = recs[k][sel]

    def _write_segment(self, act, rows, recs, steps):
        """Write the segment's records of the running slots ``act`` (trials ``rows``) up to each trial's
        horizon; returns (which of their [A, steps] records are in it, steps recorded per slot)."""
        cols = self.slot_t[act, None] + 1 + np.arange(steps)[None]               # [A, S]
        valid = cols <= self.trials.horizon[rows][:, None]
        rr, cc = np.broadcast_to(rows[:, None], cols.shape)[valid], cols[valid]
        self._write(rr, cc, {k: recs[k][act][valid] for k in self.trials.keep})
        n_new = valid.sum(axis=1)
        np.add.at(self.trial_steps, self.trials.run[rows], n_new)
        self.slot_t[act] += n_new
        return valid, n_new

    def _mark_finished(self, act, rows, valid, recs, steps):
        """finished = fallen, or (goal demos: noisy planes, walk) fallen or past the goal: the metrics' own
        definitions applied to this segment's traces, with the trial's start position prepended."""
        x0 = self.x0[rows, None]
        seg_x = np.concatenate([x0, np.where(valid, recs["x_m"][act], x0)], axis=1)
        seg_t = np.concatenate([np.zeros((rows.size, 1)), np.where(valid, recs["terminated"][act], 0.0)], axis=1)
        goal = self.trials.stops_on_goal[rows]
        if goal.any():
            self.finished[rows[goal]] |= M.done_for_goal(seg_x[goal], seg_t[goal], M.GOAL_M)
        if (~goal).any():
            self.finished[rows[~goal]] |= M.fall_step(seg_t[~goal]) <= steps

    def _hold_last_values(self, slots, trials):
        """Fill the steps after a stopped trial's last recorded one with its last values."""
        for s_, tr in zip(slots, trials):
            t, j = self.slot_t[s_], self.trials.run[tr]
            if t < self.trials.horizon[tr]:
                traces = self.traces[j]
                for k in traces:
                    traces[k][self.trials.index[tr], t + 1:] = traces[k][self.trials.index[tr], t]


def shrink_ladder(batch: int, min_batch: int = SHRINK_MIN_BATCH, factor: float = SHRINK_FACTOR) -> tuple[int, ...]:
    """Batch sizes a shrinking pool steps down through: ``batch``, then each size divided by ``factor``
    (rounded up, to a multiple of ``SHRINK_MULTIPLE`` above it), while at least ``min_batch`` (below about
    500 environments a GPU step costs about the same whatever the batch: its kernels are latency-bound).
    A smaller factor wastes fewer idle slots and costs more compilations (on background threads)."""
    if batch < 1 or min_batch < 1 or not factor > 1:
        raise ValueError(f"batch={batch} and min_batch={min_batch} must be >= 1, factor={factor} > 1")
    sizes = [int(batch)]
    while True:
        nxt = -(-sizes[-1] // factor)
        if nxt > SHRINK_MULTIPLE:
            nxt = -(-nxt // SHRINK_MULTIPLE) * SHRINK_MULTIPLE
        nxt = int(nxt)
        if nxt < min_batch or nxt >= sizes[-1]:
            return tuple(sizes)
        sizes.append(nxt)


def policy_scan(env, policy, steps: int, recfn):
    """``run(params, normalizer, state[B], carry, first[B]) -> ((state, carry, first), recfn(state)[steps])``:
    ``steps`` control steps in one ``lax.scan``, the policy acting on each step's state (``policy.act_fn``:
    a network reads the observation) and ``vmap`` of the environment method ``policy.env_step`` applying its
    action; ``first`` (1.0 = a trial starts here) resets the policy's carry (recurrent state, a controller's
    state machine) at the first step only. Not jitted (callers jit it, or scan it inside their own jitted
    function)."""
    act = policy.act_fn()
    step = jax.vmap(getattr(env, policy.env_step))

    def run(params, norm, state, carry, first):
        def body(c, _):
            state, carry, reset_flag = c
            carry, action = act(norm, params, carry, state, reset_flag)
            state = step(state, action)
            return (state, carry, jnp.zeros_like(reset_flag)), recfn(state)
        return jax.lax.scan(body, (state, carry, first), None, length=steps)
    return run


def policy_scan_many(env, policy, steps: int, recfn):
    """As ``policy_scan`` for P policies of ``policy``'s architecture in one batch:
    ``run(params[P], normalizer[P], values[P], pol[B], state[B], carry, first[B])``, slot b acting with policy
    ``pol[b]`` (every policy's action and recurrent state are computed for every slot, the slot's own kept) and
    stepping its environment with its policy's numbers ``values`` (``BipedEnv.with_member_values``)."""
    act = policy.act_fn()
    step = jax.vmap(lambda v, s, a: getattr(env.with_member_values(v) if v else env, policy.env_step)(s, a))

    def run(params, norm, values, pol, state, carry, first):
        slot_values = jax.tree.map(lambda x: x[pol], values)
        rows = jnp.arange(pol.shape[0])
        pick = lambda x: x[pol, rows]                        # [P, B, ...] -> the slots' own [B, ...]

        def body(c, _):
            state, carry, reset_flag = c
            carries, actions = jax.vmap(act, (0, 0, None, None, None))(norm, params, carry, state, reset_flag)
            carry, action = jax.tree.map(pick, carries), jax.tree.map(pick, actions)
            state = step(slot_values, state, action)
            return (state, carry, jnp.zeros_like(reset_flag)), recfn(state)
        return jax.lax.scan(body, (state, carry, first), None, length=steps)
    return run


def _policy_args(policies, values) -> tuple:
    """(parameters, normalisers, values) of P policies stacked on a leading axis: the many-policy segment's
    policy arguments (the slots' policy indices follow them)."""
    stack = lambda *xs: jnp.stack([jnp.asarray(x) for x in xs])
    return (jax.tree.map(stack, *[p.params for p in policies]),
            jax.tree.map(stack, *[p.normalizer for p in policies]),
            {k: jnp.asarray(v) for k, v in values.items()})


def _n_policies(pargs) -> int:
    """0 for one policy's arguments (params, normalizer), else the number of stacked policies."""
    return 0 if len(pargs) == 2 else int(jax.tree.leaves(pargs[0])[0].shape[0])


def record(state) -> dict:
    return {"x_m": state.metrics["x_m"], "terminated": state.metrics["terminated"],
            "speed_cmd_mps": state.info["speed_cmd_mps"], "phase": state.info["phase"],
            "termination_cause": state.info["termination_cause"], "qpos": state.pipeline_state.qpos}


def _host(recs, keep) -> dict[str, np.ndarray]:
    got = jax.device_get({k: recs[k] for k in keep})
    return {k: np.asarray(v, dtype=np.float64 if v.dtype != np.int32 else v.dtype) for k, v in got.items()}
