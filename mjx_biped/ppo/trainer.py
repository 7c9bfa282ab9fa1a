"""The PPO training loop: one jitted update (rollout + GAE + epochs of minibatch SGD), sharded over devices.

Multi-device: the environments (and so the batch) are split over all devices of a 1-D mesh ("d"); each device
rolls out its ``num_envs / D`` environments, computes its advantages, and runs the same sequence of
minibatch steps on its share of every minibatch (``minibatch_size / D`` samples); gradients, losses, the KL
of the early stop and the normaliser statistics are averaged / summed over devices (``pmean`` / ``psum``), so
parameters and optimizer state stay identical (replicated) everywhere. Written with ``jax.shard_map``, so the
same code runs on one device, on several, and across hosts after ``jax.distributed.initialize()``.

Populations (``build(..., members=M, varying=...)``, ``mjx_biped.ppo.population``): M members that differ only
in their seed and in environment member-data fields (reward weights, decay alpha, RSI, ...) train as ONE program -
the per-device update is ``vmap``ped over a leading member axis of every TrainState leaf (parameters, optimizer
states, normalisers, environment states, keys) and of the ``varying`` fields' values, which the environment
reads as arrays; so member i computes what the single run of its configuration and seed computes (up to float
round-off of the batched kernels). A member whose loss or parameters become non-finite keeps its last finite
state (the update is a select per member) and is reported; the others go on. Each member writes the run
directory a single run writes (``<run_dir>/<name>/seed<k>/``), so its checkpoints, exports and curves are those
of a single run.

Python only runs between updates (logging, checkpoints, the signal and time-limit checks); nothing Python runs
inside an update.
"""

from __future__ import annotations

import contextlib
import dataclasses
import signal
import threading
import time
from pathlib import Path
from typing import Any, Callable

import flax
import jax
import jax.numpy as jnp
import numpy as np
import optax
from mjx_biped import _quiet_warp  # noqa: F401  (before brax / mujoco.mjx: silences Warp's probe)
from brax.training.acme import running_statistics, specs
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from mjx_biped import registry
from mjx_biped.ppo import checkpoint as ckpt_lib
from mjx_biped.ppo import losses as loss_lib
from mjx_biped.ppo import population as pop_lib
from mjx_biped.ppo import rollout as rollout_lib
from mjx_biped.ppo import runlog
from mjx_biped.ppo import schedules
from mjx_biped.ppo.configs import ConfigError, PPOConfig, TrainConfig, validate
from mjx_biped.ppo.networks import ActorCritic, make_actor_critic
from mjx_biped.ppo.time_budget import TimeBudget

AXIS = "d"
MEMBERS = "members"       # the vmapped member axis of a population's update


@flax.struct.dataclass
class TrainState:
    params: Any
    opt_state: Any
    normalizer: Any
    env_state: Any      # sharded over devices (leading axis = environments)
    carry: Any          # recurrent hidden state, sharded like env_state (empty for the MLP)
    key: jax.Array
    update: jax.Array   # int32: number of updates done


# --------------------------------------------------------------------------------------------- environment
def make_env(cfg: TrainConfig):
    """The raw (unbatched) environment (``mjx_biped.registry``) and its episode length in control steps."""
    try:
        env_cfg = registry.make_config(cfg.env, config_overrides=cfg.env_overrides)
    except (ValueError, TypeError) as e:
        raise ConfigError(f"environment config: {e}") from e
    env = registry.load(cfg.env, config=env_cfg)
    return env, (cfg.ppo.episode_length or registry.episode_steps(cfg.env, env_cfg))


# -------------------------------------------------------------------------------------------------- build
@dataclasses.dataclass
class Trainer:
    cfg: TrainConfig
    env: Any              # wrapped (vmap + episode) environment
    raw_env: Any
    nets: ActorCritic
    optimizer: optax.GradientTransformation
    mesh: Mesh
    state_spec: TrainState
    init_fn: Callable     # key -> TrainState (members > 1: keys [M, 2] -> the members' states, stacked)
    update_fn: Callable   # TrainState -> (TrainState, metrics); members > 1: (TrainState, values, active [M])
                          # -> (TrainState, metrics [M]), ``values`` the ``varying`` fields' arrays [M, ...]
    members: int = 1
    varying: tuple = ()   # environment member-data fields that differ between the members

    @property
    def num_devices(self) -> int:
        return self.mesh.devices.size


def make_optimizer(p) -> optax.GradientTransformation:
    def make(learning_rate):
        tx = [optax.clip_by_global_norm(p.max_grad_norm)] if p.max_grad_norm else []
        return optax.chain(*tx, optax.adam(learning_rate, eps=p.adam_eps))
    return optax.inject_hyperparams(make)(learning_rate=p.learning_rate.start)


def _strong(tree):
    """Drop weak types (e.g. brax's log-std parameter) so that update's input and output types agree and
    the update compiles once."""
    return jax.tree.map(lambda x: jnp.asarray(x, dtype=jnp.asarray(x).dtype), tree)


def _specs(population: bool = False) -> TrainState:
    """Replicated: parameters, optimizer, normaliser, key, counter. Split over devices: envs and carries (their
    axis 1 in a population, whose axis 0 is the member)."""
    envs = P(None, AXIS) if population else P(AXIS)
    return TrainState(params=P(), opt_state=P(), normalizer=P(), env_state=envs, carry=envs, key=P(), update=P())


def build(cfg: TrainConfig, devices=None, env=None, members: int = 1, varying=()) -> Trainer:
    """Validate (pure Python, nothing compiled), then build the env, networks and jitted functions.
    ``members`` > 1: a population of that many members trained as one program (module doc), whose
    environment fields ``varying`` (member data) are per-member inputs of the update."""
    devices = list(devices if devices is not None else jax.devices())
    D = len(devices)
    validate(cfg, D)
    if int(members) != members or members < 1:
        raise ConfigError(f"members={members!r}: expected an integer >= 1")
    if env is None:
        raw_env, episode_length = make_env(cfg)
    else:
        raw_env, episode_length = env, cfg.ppo.episode_length or getattr(env, "episode_length", 1000)
    p, net_cfg = cfg.ppo, cfg.network
    truncates = rollout_lib.env_truncates_itself(raw_env)
    env_w = rollout_lib.wrap_for_training(raw_env, episode_length, truncates)
    varying = tuple(varying)
    if varying and members < 2:
        raise ConfigError(f"varying={varying}: member data needs a population (members >= 2)")
    obs_size = int(raw_env.observation_size)
    nets = make_actor_critic(net_cfg, obs_size, int(raw_env.action_size), p.normalize_observations)
    optimizer = make_optimizer(p)
    mesh = Mesh(np.asarray(devices), (AXIS,))
    spec = _specs(members > 1)
    program = _Program(p=p, raw_env=raw_env, env=env_w, episode_length=episode_length, truncates=truncates,
                       nets=nets, optimizer=optimizer, obs_size=obs_size, n_local=p.num_envs // D,
                       mb_local=p.minibatch_size // D, population=members > 1)
    init_fn = _make_init_fn(program, mesh, spec, members)
    update_fn = _make_update_fn(program, mesh, spec, members)
    return Trainer(cfg, env_w, raw_env, nets, optimizer, mesh, spec, init_fn, update_fn, int(members), varying)


@dataclasses.dataclass(frozen=True, eq=False)
class _Program:
    """What one device's init and update are traced from besides their inputs: the PPO settings, the
    environment, networks and optimizer, and the per-device sizes."""
    p: PPOConfig
    raw_env: Any
    env: Any                  # raw_env wrapped for training (vmap + episode)
    episode_length: int
    truncates: bool           # the raw environment truncates its episodes itself
    nets: ActorCritic
    optimizer: optax.GradientTransformation
    obs_size: int
    n_local: int              # environments per device
    mb_local: int             # samples per device in a minibatch
    population: bool = False  # the update is vmapped over members (axis MEMBERS)

    @property
    def n_minibatches(self) -> int:
        """Minibatches per epoch."""
        return self.p.samples_per_update // self.p.minibatch_size


def _make_init_fn(program: _Program, mesh: Mesh, spec: TrainState, members: int) -> Callable:
    """The jitted init: key -> TrainState (members > 1: keys [M, 2] -> the members' states, stacked)."""
    # The initial environment state is a placeholder that is done everywhere: the first rollout step replaces
    # every environment by the first update's reset state (the rollout's lazy reset), so that ``init`` compiles
    # no environment code (on a GPU the environment is most of what there is to compile).
    env_shape = jax.eval_shape(lambda k: program.env.reset(jax.random.split(k, program.n_local)),
                               jax.random.PRNGKey(0))
    init_one = jax.jit(jax.shard_map(lambda key: _init_local(program, env_shape, key), mesh=mesh, in_specs=P(),
                                     out_specs=_specs(), check_vma=False))
    if members > 1:
        # the members' initial states are the single runs' ones, stacked (a vmapped init program hung
        # intermittently on the CPU; docs/performance.md, "Populations of seeds")
        return lambda keys: stack_members([init_one(k) for k in keys], mesh, spec)
    return init_one


def _make_update_fn(program: _Program, mesh: Mesh, spec: TrainState, members: int) -> Callable:
    """The jitted update over the mesh, its input state donated: TrainState -> (TrainState, metrics); members
    > 1: the guarded update vmapped over the members, (TrainState, values, active [M]) -> (TrainState,
    metrics [M])."""
    guarded = lambda ts, values=None, active=True: _guarded_update(program, ts, values, active)
    if members > 1:
        step_fn, in_specs = jax.vmap(guarded, axis_name=MEMBERS), (spec, P(), P())
    else:
        step_fn, in_specs = (lambda ts: guarded(ts)), (spec,)
    return jax.jit(jax.shard_map(step_fn, mesh=mesh, in_specs=in_specs, out_specs=(spec, P()), check_vma=False),
                   donate_argnums=0)


def _init_local(program: _Program, env_shape, key) -> TrainState:
    """One device's initial state: fresh parameters, optimizer state and normaliser, and a placeholder
    environment state (zeros shaped like ``env_shape``) that is done everywhere."""
    nets = program.nets
    k_params, k_run = jax.random.split(key)
    params = nets.init(k_params)
    normalizer = running_statistics.init_state(specs.Array((program.obs_size,), jnp.dtype("float32")))
    env_state = jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), env_shape)
    env_state = env_state.replace(done=jnp.ones_like(env_state.done))
    ts = TrainState(params=params, opt_state=program.optimizer.init(params), normalizer=normalizer,
                    env_state=env_state, carry=nets.initial_carry(program.n_local), key=k_run,
                    update=jnp.zeros((), jnp.int32))
    return _strong(ts)


def _guarded_update(program: _Program, ts: TrainState, values=None, active=True):
    """The update, applied only where its loss and new parameters are finite (and the member is active):
    otherwise the state stays the one before it; ``finite_loss`` / ``finite_params`` say which failed."""
    new, metrics = _update_local(program, ts, values)
    loss_ok = jnp.isfinite(metrics["total_loss"])
    params_ok = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree.leaves(new.params)]))
    keep = active & loss_ok & params_ok
    new = jax.tree.map(lambda n, o: jnp.where(keep, n, o), new, ts)
    return new, {**metrics, "finite_loss": loss_ok.astype(jnp.float32),
                 "finite_params": params_ok.astype(jnp.float32)}


def _update_local(program: _Program, ts: TrainState, values=None):
    """One device's PPO update: roll out its environments, compute advantages, run the epochs of minibatch
    SGD and update the normaliser; returns (the new state, the update's metrics)."""
    p, nets, n_local = program.p, program.nets, program.n_local
    T, samples, total = p.unroll_length, p.samples_per_update, p.total_env_steps
    env_m = _member_env(program, values)
    dev = jax.lax.axis_index(AXIS)
    key, k_reset, k_roll, k_sgd = jax.random.split(ts.key, 4)
    local_rows = lambda x: jax.lax.dynamic_slice_in_dim(x, dev * n_local, n_local, axis=0)
    reset_state = env_m.reset(local_rows(jax.random.split(k_reset, p.num_envs)))
    steps_before = ts.update * samples
    progress0 = schedules.progress_at(steps_before, total)
    state, carry, carry0, data, stats = rollout_lib.unroll(
        env_m, nets, ts.normalizer, ts.params, ts.env_state, reset_state, ts.carry, k_roll,
        progress0, jnp.float32(p.num_envs / total), T, local_rows=local_rows, num_envs_global=p.num_envs)
    _, _, bootstrap = nets.step(ts.normalizer, ts.params, carry, state.obs, state.done)
    vs, adv = loss_lib.compute_advantages(
        data.reward, data.value, bootstrap, data.discount, data.truncation, gamma=p.discount,
        lam=p.gae_lambda, mode=p.advantage, reward_scaling=p.reward_scaling)

    progress1 = schedules.progress_at((ts.update + 1) * samples, total)
    lr = schedules.value(p.learning_rate, progress1)
    ent = schedules.value(p.entropy_coef, progress1)
    opt_state = ts.opt_state._replace(hyperparams={**ts.opt_state.hyperparams, "learning_rate": lr})
    batch = loss_lib.Batch(obs=data.obs, raw_action=data.raw_action, log_prob=data.log_prob,
                           advantage=adv, value_target=vs, reset=data.reset)   # [T, n_local]
    run_epoch = lambda c, k: _epoch(program, ts.normalizer, batch, carry0, ent, dev, c, k)
    (params, opt_state, stopped), m = jax.lax.scan(
        lambda c, k: _unless_stopped(run_epoch, c, k, program.population), (ts.params, opt_state, jnp.asarray(False)),
        jax.random.split(k_sgd, p.num_epochs))
    normalizer = ts.normalizer
    if p.normalize_observations:
        normalizer = running_statistics.update(ts.normalizer, data.obs, pmap_axis_name=AXIS)
    metrics = _update_metrics(p, m, stopped, lr, ent, progress1, data, stats, adv)
    new = TrainState(params=params, opt_state=opt_state, normalizer=normalizer, env_state=state,
                     carry=carry, key=key, update=ts.update + 1)
    return new, metrics


def _member_env(program: _Program, values):
    """A member's training environment: the shared one with this member's data fields ``values`` (traced) set;
    the shared one itself without values."""
    if not values:
        return program.env
    return rollout_lib.wrap_for_training(program.raw_env.with_member_values(values), program.episode_length,
                                         program.truncates)


# Epochs after the KL early stop are skipped, not computed and discarded (set False to compute them: tests).
SKIP_STOPPED_EPOCHS = True


def _unless_stopped(run_epoch, c, k, population=False):
    """``run_epoch(c, k)``, or, once the KL stop has stopped the update (``c[2]``), ``c`` unchanged with the
    epoch's metrics zero and ``computed`` 0: one ``lax.cond`` per epoch (a predicate read-back per epoch, not
    per minibatch). The minibatch steps after the stop inside an epoch still run as selects (``_sgd_step``),
    and so do a population's epochs until every member has stopped (the predicate is their minimum over the
    member axis: a cond on a per-member flag would be a select of both branches). The parameters are the
    same either way."""
    if not SKIP_STOPPED_EPOCHS:
        return run_epoch(c, k)
    stopped = c[2]
    if population:
        stopped = jax.lax.pmin(stopped.astype(jnp.int32), MEMBERS) > 0

    def run(c, k):      # a member stopped before this epoch (population) does not count its steps
        c_new, m = run_epoch(c, k)
        return c_new, {**m, "computed": m["computed"] * (1.0 - c[2].astype(jnp.float32))}
    m_shape = jax.eval_shape(run, c, k)[1]
    skipped = lambda c, k: (c, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), m_shape))
    return jax.lax.cond(stopped, skipped, run, c, k)


def _epoch(program: _Program, normalizer, batch, carry0, entropy_coef, dev, c, k):
    """One epoch (a ``lax.scan`` step over epochs): shuffle this device's samples (whole environments for a
    recurrent policy) into minibatches and run an SGD step on each; ``c`` = (params, opt_state, stopped)."""
    nets, T, n_local = program.nets, program.p.unroll_length, program.n_local
    mb_local, n_minibatches = program.mb_local, program.n_minibatches
    k_perm, k_loss = jax.random.split(jax.random.fold_in(k, dev))
    if nets.recurrent:
        segs = mb_local // T
        perm = jax.random.permutation(k_perm, n_local)
        mbs = jax.tree.map(lambda x: jnp.swapaxes(
            jnp.take(x, perm, axis=1).reshape((T, n_minibatches, segs) + x.shape[2:]), 0, 1), batch)
        c0 = jax.tree.map(lambda x: jnp.take(x, perm, axis=0).reshape(
            (n_minibatches, segs) + x.shape[1:]), carry0)
    else:
        perm = jax.random.permutation(k_perm, T * n_local)
        mbs = jax.tree.map(lambda x: jnp.take(x.reshape((T * n_local,) + x.shape[2:]), perm, axis=0)
                           .reshape((n_minibatches, mb_local) + x.shape[2:]), batch)
        c0 = jnp.zeros((n_minibatches,))
    keys = jax.random.split(k_loss, n_minibatches)
    if not nets.recurrent:
        body = lambda cc, xs: _sgd_step(program, normalizer, cc, (xs[0], (), xs[2]), entropy_coef)
    else:
        body = lambda cc, xs: _sgd_step(program, normalizer, cc, xs, entropy_coef)
    c, m = jax.lax.scan(body, c, (mbs, c0, keys))
    return c, m


def _sgd_step(program: _Program, normalizer, carry, mb, entropy_coef):
    """One minibatch step (a ``lax.scan`` step): the PPO loss's gradient averaged over devices, applied unless
    the KL early stop has stopped the epochs; ``carry`` = (params, opt_state, stopped)."""
    p, optimizer = program.p, program.optimizer
    params, opt_state, stopped = carry
    batch, carry0, key = mb
    grad_fn = jax.value_and_grad(loss_lib.ppo_loss, has_aux=True)
    (_, metrics), grads = grad_fn(params, normalizer, batch, carry0, key, nets=program.nets,
                                  clip_epsilon=p.clip_epsilon, entropy_coef=entropy_coef,
                                  vf_coef=p.vf_coef, normalize_advantage=p.normalize_advantage,
                                  axis_name=AXIS)
    grads = jax.lax.pmean(grads, AXIS)
    metrics = jax.lax.pmean(metrics, AXIS)
    stop = stopped
    if p.target_kl is not None:
        stop = jnp.logical_or(stopped, metrics["approx_kl"] > 1.5 * p.target_kl)

    # a select, not lax.cond: a conditional costs a device-to-host copy of its predicate (a stream
    # synchronisation) per minibatch on a GPU; the update is computed either way, kept unless stopped
    updates, new_opt = optimizer.update(grads, opt_state, params)
    keep_old = lambda new, old: jnp.where(stop, old, new)
    params = jax.tree.map(keep_old, optax.apply_updates(params, updates), params)
    opt_state = jax.tree.map(keep_old, new_opt, opt_state)
    metrics["sgd_steps"] = 1.0 - stop.astype(jnp.float32)
    metrics["computed"] = jnp.ones((), jnp.float32)   # 0 in an epoch after the stop (_unless_stopped)
    return (params, opt_state, stop), metrics


def _update_metrics(p, m, stopped, lr, ent, progress1, data, stats, adv) -> dict:
    """An update's metrics (summed or averaged over devices): the SGD steps' losses ``m`` averaged, the
    schedules' values, the rollout's episodes and per-step statistics."""
    psum = lambda x: jax.lax.psum(jnp.sum(x), AXIS)
    count = psum(stats.count)
    per_ep = lambda s: jnp.where(count > 0, psum(s) / jnp.maximum(count, 1.0), jnp.nan)
    n_steps = jnp.float32(p.unroll_length * p.num_envs)
    # losses averaged over the minibatch steps computed (a NaN among them stays NaN: the non-finite guard)
    w = m["computed"]
    metrics = {k: jnp.sum(v * w) / jnp.sum(w) for k, v in m.items() if k not in ("sgd_steps", "computed")}
    metrics.update({
        "sgd_steps": jnp.sum(m["sgd_steps"]), "kl_stopped": stopped.astype(jnp.float32),
        "learning_rate": lr, "entropy_coef": ent, "progress": progress1,
        "episodes": count, "episode/reward": per_ep(stats.reward), "episode/length": per_ep(stats.length),
        "reward_per_step": psum(data.reward) / n_steps,
        "done_fraction": psum(1.0 - data.discount) / n_steps,
        "value_mean": psum(data.value) / n_steps, "advantage_std": jnp.sqrt(psum(adv ** 2) / n_steps),
    })
    for k in stats.metrics:
        metrics[f"episode/{k}"] = per_ep(stats.metrics[k])
    for k in stats.step_metrics:
        metrics[f"step/{k}"] = psum(stats.step_metrics[k]) / n_steps
    if "speed_error_mps" in stats.step_metrics:
        # |episode-mean speed - episode-mean commanded speed| over the episodes that ended
        metrics["episode/speed_error_mps"] = per_ep(stats.speed_error)
    return metrics


def initial_state(trainer: Trainer, seed: int | None = None, seeds=None) -> TrainState:
    """The initial state of the run of ``seed`` (default: the config's), or of a population's ``seeds``."""
    if trainer.members > 1:
        if seeds is None or len(seeds) != trainer.members:
            raise ValueError(f"a population of {trainer.members} members needs {trainer.members} seeds, got {seeds}")
        key = jnp.stack([jax.random.PRNGKey(int(s)) for s in seeds])
    else:
        key = jax.random.PRNGKey(trainer.cfg.seed if seed is None else seed)
    return trainer.init_fn(jax.device_put(key, NamedSharding(trainer.mesh, P())))


def member(ts: TrainState, i: int) -> TrainState:
    """Member ``i`` of a population state (a single run's state), as host (numpy) arrays: one transfer of
    the whole state, no per-leaf device operations."""
    return jax.tree.map(lambda x: x[i], jax.device_get(ts))


def stack_members(states, mesh: Mesh, spec: TrainState) -> TrainState:
    """A population state from single-run states (initial or restored), placed by the population's ``spec``."""
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *states)

    def place(field):
        sharding = NamedSharding(mesh, getattr(spec, field))
        return jax.tree.map(lambda x: jax.device_put(x, sharding), getattr(stacked, field))
    return TrainState(**{f.name: place(f.name) for f in dataclasses.fields(TrainState)})


def state_for_checkpoint(trainer: Trainer, ts: TrainState) -> TrainState:
    if trainer.cfg.checkpoint_env_state:
        return ts
    return ts.replace(env_state=None, carry=None)


def checkpoint_meta(trainer: Trainer) -> dict:
    """What a checkpoint's JSON holds beside the arrays: enough to rebuild the policy without the env."""
    return {"train_config": trainer.cfg.to_dict(), "observation_size": int(trainer.raw_env.observation_size),
            "action_size": int(trainer.raw_env.action_size), "samples_per_update": trainer.cfg.ppo.samples_per_update}


class NonFiniteError(RuntimeError):
    """A training update produced a non-finite loss or parameters (nothing of it was applied)."""


class Interrupted(RuntimeError):
    """SIGINT or SIGTERM during training: the last finished update was checkpointed and the run stopped."""


class TimeLimitReached(RuntimeError):
    """The ``time_budget`` of ``train`` would be exceeded by another update: the last finished update was
    checkpointed and the run stopped (``update`` None: the program was not started, nothing was written)."""

    def __init__(self, message: str, update: int | None = None):
        super().__init__(message)
        self.update = update


@contextlib.contextmanager
def _stop_on_signals():
    """While training: SIGINT / SIGTERM set ``flag["signal"]`` (checked between updates) instead of raising
    inside an update, whose input state is donated to it. Only in the main thread (signals need it)."""
    flag = {"signal": None}
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return
    old = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}

    def handler(signum, _frame):
        flag["signal"] = signal.Signals(signum).name
    for sig in old:
        signal.signal(sig, handler)
    try:
        yield flag
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def non_finite(metrics) -> list[str]:
    """Per member (a list of one for a single run): "" if the update was finite, else what was not."""
    loss, params = (np.ravel(metrics[k]) for k in ("finite_loss", "finite_params"))
    return [" and ".join(w for w, ok in (("loss", lo), ("parameters", pa)) if not ok) for lo, pa in zip(loss, params)]


# ---------------------------------------------------------------------------------------------- the loop
def train(cfg, run_dir: str | Path | None, *, resume: bool = False, num_updates: int | None = None,
          devices=None, env=None, log=print, progress_line: bool = True,
          trainer: Trainer | None = None, seeds=None,
          time_budget: TimeBudget | None = None) -> tuple[Trainer, TrainState, list]:
    """Train (or resume) and return (trainer, final state, metric rows).

    ``cfg``: a TrainConfig, or a list of them - the members of a population (``mjx_biped.ppo.population``;
    they must form one group). ``seeds`` (two or more): the population of ``cfg`` at these seeds.
    ``run_dir`` None: no files (tests, benchmarks). ``num_updates``: stop after that many updates in total
    (the schedules still run to ``total_env_steps``; used by the resume test and benchmarks).
    ``trainer``: an already built Trainer for the same program (reuses its compiled functions).
    A population's member ``<name>`` / seed k writes ``run_dir/<name>/seed<k>`` (``population.member_dir``);
    the returned state has a leading member axis and the rows are one list per member.
    ``time_budget`` (``mjx_biped.ppo.time_budget``; one may span several calls): raise ``TimeLimitReached``
    without starting when a further program is predicted not to fit in what is left (the first always starts),
    and after an update when another one and its checkpoint would end past the limit (that update is
    checkpointed first, so a resume continues from it).
    """
    t_start = time.perf_counter()
    if time_budget is not None:
        if not time_budget.allows_start():
            raise TimeLimitReached(f"time limit: not started ({time_budget.describe()}; starting a program was "
                                   f"predicted to take {time_budget.startup_s:.1f} s)")
        time_budget.program_starts()
    if seeds is not None and len(seeds) > 1:
        if isinstance(cfg, (list, tuple)):
            raise ValueError("train(): give a list of members or seeds, not both")
        cfg = [dataclasses.replace(cfg, seed=int(s)) for s in seeds]
    cfgs = list(cfg) if isinstance(cfg, (list, tuple)) else None
    if cfgs is not None and len(cfgs) == 1:
        cfg, cfgs = cfgs[0], None
    if cfgs is not None:
        pop_lib.check_members(cfgs)
        cfg = cfgs[0]
        varying = pop_lib.varying_fields(cfgs)
    else:
        varying = ()
    M = len(cfgs) if cfgs else 1
    if trainer is None:
        trainer = build(cfg, devices=devices, env=env, members=M, varying=varying)
    elif (pop_lib.static_part(trainer.cfg) != pop_lib.static_part(cfg) or trainer.members != M
          or trainer.varying != varying or (M == 1 and dataclasses.replace(trainer.cfg, seed=0)
                                            != dataclasses.replace(cfg, seed=0))):
        raise ValueError("train(): the given trainer was built for another config or population size")
    p = cfg.ppo
    run_dir = Path(run_dir) if run_dir is not None else None
    member_cfgs = cfgs or [cfg]
    names = [pop_lib.member_name(c) for c in member_cfgs]
    dirs = ([None] * M if run_dir is None else [pop_lib.member_dir(run_dir, c) for c in cfgs] if cfgs
            else [run_dir])
    ckpt_dirs = [d / "checkpoints" if d is not None else None for d in dirs]

    ts = initial_state(trainer, seed=cfg.seed, seeds=[c.seed for c in cfgs] if cfgs else None)
    if resume:
        if any(c is None or ckpt_lib.latest_step(c) is None for c in ckpt_dirs):
            raise FileNotFoundError(f"--resume: no checkpoint under {[str(c) for c in ckpt_dirs]}")
        # the restore target needs only shapes and dtypes: host zeros shaped like one member
        one = jax.tree.map(lambda x: np.zeros(x.shape[1:], x.dtype), ts) if cfgs else ts
        target = state_for_checkpoint(trainer, one)
        restored, steps = [], []
        for c in ckpt_dirs:
            r, _, step = ckpt_lib.restore(c, target)
            restored.append(r)
            steps.append(step)
        if len(set(steps)) != 1:
            raise ValueError(f"--resume: the members' latest checkpoints are of different updates "
                             f"{dict(zip(names, steps))}")
        new = stack_members(restored, trainer.mesh, trainer.state_spec) if cfgs else restored[0]
        if not cfg.checkpoint_env_state:
            new = new.replace(env_state=ts.env_state, carry=ts.carry)
        ts = new
        log(f"resumed from {', '.join(str(c) for c in ckpt_dirs)} at update {steps[0]}")

    if run_dir is not None and cfgs:
        pop_lib.record(run_dir, cfgs)
    values = jax.device_put(pop_lib.member_values(cfgs, varying) if cfgs else {},
                            NamedSharding(trainer.mesh, P()))
    active = np.ones(M, bool)
    start_update = int(jnp.ravel(ts.update)[0])
    loggers = [runlog.RunLogger(d, c, resume=resume, resume_update=start_update, log=log) if d is not None else None
               for d, c in zip(dirs, member_cfgs)]
    last = p.num_updates if num_updates is None else min(num_updates, p.num_updates)
    history = [[] for _ in range(M)]
    t_first = None
    t_loop0 = time.perf_counter()

    def save(which, update):
        if time_budget is not None:
            time_budget.save_starts()
        host = jax.device_get(ts) if cfgs and any(ckpt_dirs[i] is not None for i in which) else None
        for i in which:
            if ckpt_dirs[i] is not None:
                one = jax.tree.map(lambda x: x[i], host) if cfgs else ts
                ckpt_lib.save(ckpt_dirs[i], int(np.ravel(one.update)[0]) if cfgs else update,
                              state_for_checkpoint(trainer, one),
                              {**checkpoint_meta(trainer), "train_config": member_cfgs[i].to_dict()},
                              cfg.keep_checkpoints)
        if time_budget is not None:
            time_budget.save_ends()

    def close_loggers(**summary):
        for lg in loggers:
            if lg is not None:
                lg.close(total_wall_s=time.perf_counter() - t_start,
                         first_update_s=(t_first - t_loop0) if t_first else None, members=M, **summary)

    with _stop_on_signals() as stop:
        for u in range(start_update, last):
            if time_budget is not None:
                time_budget.update_starts()
            if cfgs:
                ts, metrics = trainer.update_fn(ts, values, jnp.asarray(active))
            else:
                ts, metrics = trainer.update_fn(ts)
            metrics = jax.device_get(metrics)
            if time_budget is not None:
                time_budget.update_ends()
            now = time.perf_counter()
            if t_first is None:
                t_first = now
            done_updates = u + 1
            env_steps = done_updates * p.samples_per_update
            # steps/s over the updates after the first (the first includes compilation), all members together
            timed = done_updates - start_update - 1
            sps = timed * p.samples_per_update * M / (now - t_first) if timed > 0 else float("nan")
            eta = (last - done_updates) * p.samples_per_update * M / sps if timed > 0 else float("nan")
            bad = non_finite(metrics)
            if not cfgs and bad[0]:
                close_loggers(stopped=f"non-finite {bad[0]} in update {done_updates}")
                raise NonFiniteError(f"update {done_updates}: non-finite {bad[0]}; the update was not applied and "
                                     f"the run stopped" + (f"; its last checkpoint ({ckpt_dirs[0]}, update "
                                     f"{ckpt_lib.latest_step(ckpt_dirs[0])}) is kept" if ckpt_dirs[0] is not None
                                     and ckpt_lib.latest_step(ckpt_dirs[0]) is not None else ""))
            if cfgs:
                failed = [i for i in range(M) if active[i] and bad[i]]
                for i in failed:
                    active[i] = False
                    reason = f"non-finite {bad[i]} in update {done_updates}"
                    log(f"member {names[i]} stopped: {reason}; its state stays at update {done_updates - 1} "
                        f"(saved); the other members go on")
                    save([i], done_updates - 1)
                    if dirs[i] is not None:
                        pop_lib.mark_stopped(dirs[i], done_updates - 1, reason)
                if not active.any():
                    log("every member stopped")
                    break
            for i in range(M):
                if not active[i]:
                    continue
                row = {"update": done_updates, "env_steps": env_steps, "wall_s": now - t_start, "steps_per_s": sps,
                       **{k: float(np.ravel(v)[i]) for k, v in metrics.items() if not k.startswith("finite_")}}
                history[i].append(row)
                if loggers[i] is not None:
                    loggers[i].write(row)
                if progress_line and (done_updates % cfg.log_every_updates == 0 or done_updates == last):
                    who = f"{names[i]} | " if cfgs else ""
                    log(who + runlog.progress_line(row, last, p.samples_per_update, eta))
            periodic = bool(cfg.checkpoint_every_updates) and done_updates % cfg.checkpoint_every_updates == 0
            # the time check comes before the save: a save of this update then serves both
            out_of_time = time_budget is not None and not time_budget.allows_update()
            if (periodic or stop["signal"] or out_of_time) and done_updates != last:
                save([i for i in range(M) if active[i]], done_updates)
            if stop["signal"] and done_updates != last:
                close_loggers(stopped=f"{stop['signal']} at update {done_updates}")
                raise Interrupted(f"{stop['signal']} at update {done_updates}: checkpoint of update "
                                  f"{done_updates} written"
                                  + (f"; continue with `python train.py --resume {run_dir}`" if run_dir else ""))
            if out_of_time and done_updates != last:
                close_loggers(stopped=f"time limit at update {done_updates}")
                raise TimeLimitReached(
                    f"time limit: stopped after update {done_updates} of {last} ({time_budget.describe()})"
                    + (f"; checkpoint of update {done_updates} written" if run_dir is not None else ""),
                    done_updates)
    if last > start_update:
        save([i for i in range(M) if active[i]], last)
    close_loggers()
    return trainer, ts, (history if cfgs else history[0])
