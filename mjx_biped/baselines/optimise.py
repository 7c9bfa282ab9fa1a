"""CMA-ES optimisation of SIMBICON's parameters, one set per commanded speed (after Wang, Fleet & Hertzmann 2009).

CMA-ES is evosax's (``evosax.algorithms.CMA_ES``); the search runs in scaled coordinates ``z``: a parameter is
``SIMBICON default + FIELD_SCALE[field] * z``, so one initial step size (``sigma_init``) suits angles, gains
and durations alike, and every search starts at Yin 2007's walking parameters. The searches of all speeds run
side by side: a generation is three compiled calls - ask every speed's CMA-ES for its candidates, roll out
every (speed, candidate, trial) in ONE vmapped batch of ``BipedEnv.step_feedback`` steps (a ``lax.scan``), and
tell each CMA-ES its candidates' objectives.

Objective of one trial (lower is better), a parameter set's objective the mean over its trials:
  ``speed_weight (v - v*)^2 + fall_weight fell (1 + unfinished) + effort_weight effort``, with
  * ``v`` the mean forward speed between ``warmup_s`` and the end of the trial (or the fall; 0 when the robot
    falls before ``warmup_s``), ``v*`` the commanded speed;
  * ``fell`` 1 when the environment's termination rule fired (height band or torso pitch, ``EnvConfig``),
    ``unfinished`` the fraction of the horizon left at the fall (so falling later is better);
  * ``effort`` the mean over the steps before the fall of ``mean_j (tau_j / tau_max_j)^2``.
Trials start from rest in the reference pose at phase 0 (right foot strike), like the evaluation's trials,
on the training terrain: ramps from ``ramp_range_deg``, stratified (trial t of n on a ramp drawn from the
t-th of n equal slices of the range, so with 2 trials one runs downhill and one uphill), drawn afresh every
generation, the same draws for every candidate of a speed (common random numbers). At the end, for each speed
the default parameters, the best candidate seen and the final CMA-ES mean are re-evaluated on the fixed
``validation_ramps_deg`` and the best of the three is kept.
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_biped import model as model_lib
from mjx_biped.baselines import simbicon as S

OPTIMISED_FIELDS = ("state_duration_s",) + tuple(f"{phase}_{k}" for phase in ("early", "late")
                                                 for k in S._STATE_TARGETS)
_SCALE_OF = {"state_duration_s": 0.1, "cd": 0.5, "cv": 0.5, "torso_rad": 0.1}
FIELD_SCALE = {f: _SCALE_OF.get(f.split("_", 1)[-1] if f != "state_duration_s" else f, 0.2)
               for f in OPTIMISED_FIELDS}
DURATION_RANGE_S = (0.05, 1.0)


@dataclasses.dataclass(frozen=True)
class OptimiseConfig:
    """The CMA-ES search (module doc); its defaults' run time is in docs/performance.md."""
    speeds_mps: tuple = (0.4, 0.8, 1.2, 1.6, 2.0)
    generations: int = 40
    population_size: int = 12
    trials: int = 2                    # per candidate and generation, stratified over ramp_range_deg
    horizon_s: float = 5.0
    warmup_s: float = 1.0
    ramp_range_deg: tuple = (-5.0, 5.0)
    validation_ramps_deg: tuple = (-5.0, -2.5, 0.0, 2.5, 5.0)
    sigma_init: float = 0.5
    fields: tuple = OPTIMISED_FIELDS
    speed_weight: float = 1.0          # per (m/s)^2
    fall_weight: float = 10.0
    effort_weight: float = 0.1
    seed: int = 0

    def __post_init__(self):
        def fail(name, value, expected):
            raise ValueError(f"OptimiseConfig.{name}={value!r}: expected {expected}")
        s = np.asarray(self.speeds_mps, float)
        if s.ndim != 1 or s.size < 1 or np.any(np.diff(s) <= 0) or np.any(s < 0) or np.any(s > 3):
            fail("speeds_mps", self.speeds_mps, "strictly increasing speeds in [0, 3] m/s")
        for name in ("generations", "population_size", "trials"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                fail(name, getattr(self, name), "an integer >= 1")
        if self.population_size < 4:
            fail("population_size", self.population_size, ">= 4 (CMA-ES needs a few candidates)")
        if not self.horizon_s > self.warmup_s >= 0:
            fail("horizon_s", (self.horizon_s, self.warmup_s), "horizon_s > warmup_s >= 0")
        for name in ("ramp_range_deg",):
            lo, hi = getattr(self, name)
            if not -15 <= lo <= hi <= 15:
                fail(name, getattr(self, name), "(lo, hi) within [-15, 15] deg")
        if not self.validation_ramps_deg or any(abs(r) > 15 for r in self.validation_ramps_deg):
            fail("validation_ramps_deg", self.validation_ramps_deg, "ramps within [-15, 15] deg")
        if not self.sigma_init > 0:
            fail("sigma_init", self.sigma_init, "> 0")
        bad = sorted(set(self.fields) - set(OPTIMISED_FIELDS))
        if bad or not self.fields or len(set(self.fields)) != len(self.fields):
            fail("fields", self.fields, f"distinct names from {OPTIMISED_FIELDS}")
        for name in ("speed_weight", "fall_weight", "effort_weight"):
            if not getattr(self, name) >= 0:
                fail(name, getattr(self, name), ">= 0")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def make_env(cfg: OptimiseConfig):
    """The training-terrain environment of the search: plane (ramps set per trial), no torso actuator,
    trials from phase 0 (no RSI), long enough for the horizon and the validation."""
    from mjx_biped.env.biped import BipedEnv
    from mjx_biped.env.config import EnvConfig
    return BipedEnv(EnvConfig.build({"torso_actuation": "none", "reset.rsi": False, "terrain.kind": "plane",
                                     "episode_length_s": cfg.horizon_s}))


class Objective:
    """The batched objective: ``trials(vectors[N, F], speed[N], ramp_rad[N])`` -> per-trial dict
    (``objective``, ``speed_mps``, ``fell``, ``fall_time_s``, ``effort``), all trials in one vmapped rollout."""

    def __init__(self, env, cfg: OptimiseConfig):
        self.env, self.cfg = env, cfg
        self.bc = S.BodyConstants.of(env.mj_model)
        self.steps = int(round(cfg.horizon_s / env.dt))
        self.warmup = int(round(cfg.warmup_s / env.dt))
        actuated = np.asarray(model_lib.actuated_joints(env.config.torso_actuation))
        self.max_tau = jnp.asarray(np.asarray(env.config.max_torque_nm)[actuated], jnp.float32)
        self.trials = jax.jit(jax.vmap(self._trial))

    def batch(self, vectors, speeds_mps, ramps_rad) -> dict:
        """Every (speed s, candidate c, trial t) in one call of ``trials``: ``vectors [S, C, F]``, ``speeds_mps
        [S]``, ``ramps_rad [S, T]`` (one speed's candidates share its ramps) -> per-trial arrays ``[S, C, T]``.
        Batches of equal size share one compilation (the search's generations; its validation where
        3 x validation ramps = candidates x trials)."""
        n_s, n_c, f = vectors.shape
        n_t = ramps_rad.shape[1]
        shape = (n_s, n_c, n_t)
        out = self.trials(jnp.broadcast_to(vectors[:, :, None], shape + (f,)).reshape(-1, f),
                          jnp.broadcast_to(jnp.asarray(speeds_mps)[:, None, None], shape).reshape(-1),
                          jnp.broadcast_to(jnp.asarray(ramps_rad)[:, None, :], shape).reshape(-1))
        return {k: v.reshape(shape) for k, v in out.items()}

    def _trial(self, vector, speed_mps, ramp_rad):
        env, cfg, bc = self.env, self.cfg, self.bc
        table = {"speeds_mps": speed_mps[None], "vectors": vector[None]}
        state = env.reset(jax.random.PRNGKey(0), speed_mps=speed_mps, ramp_rad=ramp_rad)
        fsm0 = S.initial_fsm(S.features_from_state(bc, state))

        def body(carry, i):
            state, fsm = carry
            fsm, fb = S.control(table, fsm, S.features_from_state(bc, state), env.dt, i == 0)
            state = env.step_feedback(state, fb)
            effort = jnp.mean((state.info["tau_nm"] / self.max_tau) ** 2)
            return (state, fsm), (state.metrics["x_m"], state.metrics["terminated"], effort)

        (_, _), (x, term, effort) = jax.lax.scan(body, (state, fsm0), jnp.arange(self.steps))
        x = jnp.concatenate([state.metrics["x_m"][None], x])                     # [T + 1], x[0] at reset
        T, W, dt = self.steps, self.warmup, env.dt
        fell_at = jnp.where(jnp.any(term > 0), jnp.argmax(term > 0) + 1, T)      # steps survived
        fell = fell_at < T
        span = (fell_at - W) * dt
        speed = jnp.where(fell_at > W, (x[fell_at] - x[W]) / jnp.maximum(span, dt), 0.0)
        alive = jnp.arange(T) < fell_at
        effort = jnp.sum(jnp.where(alive, effort, 0.0)) / jnp.maximum(fell_at, 1)
        objective = (cfg.speed_weight * (speed - speed_mps) ** 2
                     + cfg.fall_weight * fell * (1.0 + (T - fell_at) / T) + cfg.effort_weight * effort)
        return {"objective": objective, "speed_mps": speed, "fell": fell.astype(jnp.float32),
                "fall_time_s": fell_at * dt, "effort": effort}


def _decode(cfg: OptimiseConfig):
    """``z [..., len(fields)]`` -> full parameter vectors ``[..., len(FIELDS)]`` (defaults elsewhere)."""
    base = jnp.asarray(S.SimbiconParams().vector(), jnp.float32)
    idx = np.array([S.FIELDS.index(f) for f in cfg.fields])
    scale = jnp.asarray([FIELD_SCALE[f] for f in cfg.fields], jnp.float32)
    dur = S.FIELDS.index("state_duration_s")

    def decode(z):
        v = jnp.broadcast_to(base, z.shape[:-1] + base.shape)
        v = v.at[..., idx].set(base[idx] + scale * z)
        return v.at[..., dur].set(jnp.clip(v[..., dur], *DURATION_RANGE_S))
    return decode


def optimise(cfg: OptimiseConfig = OptimiseConfig(), log=print) -> S.SimbiconTable:
    """Run the CMA-ES searches (module doc); returns the table of the kept parameter sets, with the search's
    config, history, validation and timings in ``info``."""
    from evosax.algorithms import CMA_ES
    from mjx_biped import provenance

    t_start = time.perf_counter()
    env = make_env(cfg)
    obj = Objective(env, cfg)
    decode = jax.jit(_decode(cfg))
    speeds = jnp.asarray(cfg.speeds_mps, jnp.float32)
    n_s, n_c, n_t, dim = len(cfg.speeds_mps), cfg.population_size, cfg.trials, len(cfg.fields)
    es = CMA_ES(population_size=n_c, solution=jnp.zeros(dim, jnp.float32))
    es_params = es.default_params.replace(std_init=jnp.float32(cfg.sigma_init))
    key = jax.random.PRNGKey(cfg.seed)
    key, k_init = jax.random.split(key)
    states = jax.vmap(es.init, (0, None, None))(jax.random.split(k_init, n_s), jnp.zeros(dim, jnp.float32),
                                                 es_params)
    # explicit dtypes: a weakly typed leaf of the initial state would make the second generation recompile
    states = jax.tree.map(lambda x: jnp.array(x, dtype=x.dtype), states)
    lo, hi = np.deg2rad(cfg.ramp_range_deg)

    @jax.jit
    def ask(states, key):
        k_ask, k_ramp = jax.random.split(key)
        z, states = jax.vmap(es.ask, (0, 0, None))(jax.random.split(k_ask, n_s), states, es_params)  # [S, C, D]
        # stratified: trial t on a ramp drawn from the t-th of n_t equal slices of the range
        width = (hi - lo) / n_t
        ramps = lo + width * (jnp.arange(n_t) + jax.random.uniform(k_ramp, (n_s, n_t)))
        return z, ramps, states

    @jax.jit
    def tell(states, key, z, fitness):
        return jax.vmap(es.tell, (0, 0, 0, 0, None))(jax.random.split(key, n_s), z, fitness, states, es_params)[0]

    def generation(states, key):
        """ask (compiled) -> every (speed, candidate, trial) in one batch (``Objective.batch``) -> tell."""
        k_ask, k_tell = jax.random.split(key)
        z, ramps, states = ask(states, k_ask)
        out = obj.batch(decode(z), speeds, ramps)                                             # [S, C, trials]
        fitness = out["objective"].mean(-1)                                                   # [S, C]
        states = tell(states, k_tell, z, fitness)
        return states, {"fitness": fitness, "fell": out["fell"].mean((1, 2)), "speed_mps": out["speed_mps"]}

    steps_per_gen = n_s * n_c * n_t * obj.steps
    history = []
    log(f"CMA-ES: {n_s} speeds {list(cfg.speeds_mps)} m/s x {n_c} candidates x {n_t} trials x {obj.steps} steps "
        f"= {steps_per_gen} env steps per generation, {cfg.generations} generations; compiling...")
    t_loop = time.perf_counter()
    for g in range(cfg.generations):
        key, k = jax.random.split(key)
        t0 = time.perf_counter()
        states, m = generation(states, k)
        fit = np.asarray(m["fitness"])
        dt = time.perf_counter() - t0
        history.append({"generation": g + 1, "best": fit.min(1).tolist(), "mean": fit.mean(1).tolist(),
                        "fell": np.asarray(m["fell"]).tolist(), "wall_s": dt})
        done = time.perf_counter() - t_loop
        eta = done / (g + 1) * (cfg.generations - g - 1)
        log(f"gen {g + 1:3d}/{cfg.generations}  best " + " ".join(f"{b:7.3f}" for b in fit.min(1))
            + f"  | falls {np.mean(m['fell']):.2f}  {dt:6.1f} s ({steps_per_gen / dt:,.0f} steps/s)  ETA {eta:5.0f} s")

    # validation: default, best seen and final mean of each speed on the fixed ramps
    ramps = jnp.deg2rad(jnp.asarray(cfg.validation_ramps_deg, jnp.float32))
    cands = jnp.stack([jnp.zeros((n_s, dim)), states.best_solution, states.mean], 1)                # [S, 3, D]
    vec = decode(cands)
    shape = (n_s, 3, ramps.size)
    val = obj.batch(vec, speeds, jnp.broadcast_to(ramps[None], (n_s, ramps.size)))
    val = {k: np.asarray(v) for k, v in val.items()}
    val_obj = val["objective"].mean(-1)                                                             # [S, 3]
    pick = val_obj.argmin(1)
    names = ("default", "best_seen", "final_mean")
    chosen = [S.SimbiconParams.from_vector(np.asarray(vec[i, pick[i]], np.float64)) for i in range(n_s)]
    validation = [{"speed_mps": float(cfg.speeds_mps[i]), "kept": names[pick[i]],
                   **{n: {"objective": float(val_obj[i, j]), "speed_mps": val["speed_mps"][i, j].tolist(),
                          "fell": val["fell"][i, j].tolist()} for j, n in enumerate(names)}}
                  for i in range(n_s)]
    for v in validation:
        log(f"  {v['speed_mps']:.2f} m/s: validation objective default {v['default']['objective']:.3f}, best seen "
            f"{v['best_seen']['objective']:.3f}, final mean {v['final_mean']['objective']:.3f} -> kept {v['kept']}")
    wall = time.perf_counter() - t_start
    info = {"source": "CMA-ES (evosax) per commanded speed, mjx_biped.baselines.optimise", "config": cfg.to_dict(),
            "objective": __doc__.split("Objective of one trial")[1].split("Trials start")[0].strip(),
            "history": history, "validation": validation, "wall_s": wall,
            "env_steps": steps_per_gen * cfg.generations + int(np.prod(shape)) * obj.steps,
            "run_info": provenance.run_info(), "seed": cfg.seed}
    log(f"done in {wall:.0f} s")
    return S.SimbiconTable(tuple(float(s) for s in cfg.speeds_mps), tuple(chosen), info)
