"""Policy transfer grids: one policy on flat ground and ramps, or on the noisy planes, in MJX (the
environment) and in PyBullet.

For every (commanded speed, ramp angle, trial): an episode of ``episode_s`` from the environment's reset
(RSI phase drawn from the trial's key, the same start state in both simulators); ``success`` = no
termination within the episode; ``speed_error_mps`` = |mean forward speed - commanded speed|, the mean
forward speed being the torso CoM's horizontal displacement over the time survived. A policy is any
callable ``obs -> action`` (numpy), optionally with ``reset()`` called before each episode (recurrent
policies); ``CheckpointPolicy`` wraps the eval suite's ``eval.policy.Policy``.
``python -m mjx_biped.parity --out DIR --transfer --policy CHECKPOINT`` runs it for a trained checkpoint in
the environment it was trained in (``env_for``); without ``--policy`` it uses the scripted ``ReferencePD``
(which falls: every entry fails).

Noisy planes (``noisy_transfer_grid``; ``--transfer-noisy``): per (plane, resolution, amplitude, speed,
trial) an episode of at most the Table-1 time limit (20 s) on the evaluation's noisy environment
(``noisy_env_for``: per-sphere ground planes) and on PyBullet's height field of the same profile
(``BulletBiped(ground_profile_m=...)``), scored as the evaluation scores it (``eval.metrics``): success =
10 m travelled before any termination, range = distance travelled up to the fall, capped at 10 m.
"""

from __future__ import annotations

import numpy as np

from mjx_biped import terrain as terrain_lib
from mjx_biped.eval import metrics
from mjx_biped.parity import envloop
from mjx_biped.parity.bullet import BulletBiped


def _run_episode(sim, env, reset_state, policy, n_steps, step_fn, bullet_ground=None, goal_m=None):
    """One episode of ``policy`` from ``reset_state``: on the MJX environment (``sim == "mjx"``) or on a fresh
    PyBullet twin built with ``bullet_ground`` (``BulletBiped`` keyword arguments: ramp or height field)."""
    if hasattr(policy, "reset"):
        policy.reset()
    if sim == "mjx":
        return envloop.run_mjx_episode(env, reset_state, policy, n_steps, step_fn=step_fn, goal_m=goal_m)
    with BulletBiped(env.config.torso_actuation, **(bullet_ground or {})) as b:
        return envloop.run_twin_episode(env, b, reset_state, policy, n_steps, sim, goal_m=goal_m)


def _held_trace(first, per_step, n_steps) -> np.ndarray:
    """``[n_steps + 1, ...]``: ``first`` (the reset state's value), then the episode's ``per_step`` values,
    the last one held after an episode that stopped early (goal or fall)."""
    per_step = np.asarray(per_step, float)
    out = np.empty((n_steps + 1,) + per_step.shape[1:])
    k = per_step.shape[0]
    out[0], out[1:k + 1] = first, per_step
    out[k + 1:] = out[k]
    return out


def _terminated_trace(ep, n_steps) -> np.ndarray:
    """``[n_steps + 1]`` bool: true from the trace index of the fall step on (the evaluation's convention)."""
    term = np.zeros(n_steps + 1, bool)
    if ep.terminated_step is not None:
        term[ep.terminated_step + 1:] = True
    return term


def _episode_result(ep, v_cmd, dt, n_steps) -> dict:
    k = ep.traj.qpos.shape[0]
    x = ep.traj.qpos[:, 0]
    survived_s = k * dt
    mean_v = float((x[-1] - ep.traj.qpos[0, 0]) / survived_s) if k > 1 else 0.0
    return {"success": ep.terminated_step is None and k == n_steps, "survived_s": survived_s,
            "mean_speed_mps": mean_v, "speed_error_mps": abs(mean_v - v_cmd)}


def transfer_grid(env, policy, speeds_mps, ramps_deg, trials: int = 1, episode_s: float = 10.0, seed: int = 0) -> list:
    """Rows {speed_mps, ramp_deg, trial, sim, success, survived_s, mean_speed_mps, speed_error_mps}."""
    import jax

    reset, step = jax.jit(env.reset), jax.jit(env.step)
    n = int(round(episode_s / env.config.ctrl_dt_s))
    rows = []
    for v in speeds_mps:
        for ramp in ramps_deg:
            for trial in range(trials):
                st = reset(jax.random.PRNGKey(seed + trial), speed_mps=v, ramp_rad=float(np.deg2rad(ramp)))
                for sim in ("mjx", "bullet"):
                    ep = _run_episode(sim, env, st, policy, n, step, {"ramp_rad": float(np.deg2rad(ramp))})
                    rows.append({"speed_mps": float(v), "ramp_deg": float(ramp), "trial": trial, "sim": sim,
                                 **_episode_result(ep, v, env.config.ctrl_dt_s, n)})
    return rows


def imitation_transfer(env, policy, speeds_mps=None, trials: int = 3, duration_s: float = 8.0,
                       warmup_s: float = 2.0, seed: int = 0) -> dict:
    """Does the policy walk like the reference in PyBullet too? The protocol of the evaluation's joints demo
    (flat ground, constant speeds, ``eval.imitation.summarise`` after ``warmup_s``; here in the policy's
    training environment with resets of its own, ``PRNGKey(seed + trial)``) run in MJX and in PyBullet from
    the same resets: ``{sim: imitation summary}`` (scalars such as ``ref_knee_rmse_deg_1.2mps``, the
    imitation RMSE against the generator's reference, and ``torso_pitch_mean_abs_deg_1.2mps``)."""
    import jax

    from mjx_biped.eval import imitation

    speeds = imitation.SPEEDS_MPS if speeds_mps is None else tuple(speeds_mps)
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    dt = env.config.ctrl_dt_s
    n = int(round(duration_s / dt))
    traces = {"mjx": [], "bullet": []}
    speed_per_trial = []
    for v in speeds:
        for trial in range(trials):
            st = reset(jax.random.PRNGKey(seed + trial), speed_mps=v, ramp_rad=0.0)
            speed_per_trial.append(float(v))
            for sim in traces:
                traces[sim].append(_padded_trace(_run_episode(sim, env, st, policy, n, step), st, n))
    out = {}
    for sim, tr in traces.items():
        q7 = np.stack([t[0] for t in tr])
        phase = np.stack([t[1] for t in tr])
        term = np.stack([t[2] for t in tr])
        out[sim] = imitation.summarise(q7, phase, term, np.asarray(speed_per_trial), int(round(warmup_s / dt)),
                                       env.reference_angles)
    return out


def _padded_trace(ep, reset_state, n_steps):
    """(q7 [T + 1, 7], phase [T + 1], terminated [T + 1]) from the reset state on; an episode that ended early
    holds its last values and counts as terminated from its fall on."""
    from mjx_biped import model as model_lib
    joints = model_lib.QPOS_JOINTS
    q = _held_trace(np.asarray(reset_state.pipeline_state.qpos, float)[joints], ep.traj.qpos[:, joints], n_steps)
    ph = _held_trace(float(reset_state.info["phase"]), ep.phase, n_steps)
    return q, ph, _terminated_trace(ep, n_steps)


def imitation_table(summaries: dict, speeds_mps=None) -> str:
    """Markdown: hip / knee / ankle imitation RMSE against the reference and mean |torso pitch| (deg) per
    speed, MJX beside PyBullet."""
    from mjx_biped.eval import imitation
    speeds = imitation.SPEEDS_MPS if speeds_mps is None else tuple(speeds_mps)
    out = ["| speed (m/s) | simulator | hip | knee | ankle | mean abs torso pitch | steps analysed |",
           "|---|---|---:|---:|---:|---:|---:|"]
    for v in speeds:
        key = imitation.speed_key(v)
        for sim, label in (("mjx", "MJX"), ("bullet", "PyBullet")):
            sc = summaries[sim]["scalars"]
            vals = [sc.get(f"ref_{j}_rmse_deg_{key}", float("nan")) for j in ("hip", "knee", "ankle")]
            vals.append(sc.get(f"torso_pitch_mean_abs_deg_{key}", float("nan")))
            out.append(f"| {v:g} | {label} | " + " | ".join(f"{x:.2f}" for x in vals)
                       + f" | {sc.get(f'imitation_steps_{key}', 0)} |")
    return "\n".join(out)


def noisy_transfer_grid(env, policy, planes, resolutions_m, amplitudes_m, speeds_mps, trials: int = 1,
                        seed: int = 0, hfield_internal_edge: bool = True) -> list:
    """Rows {plane, resolution_m, amplitude_m, speed_mps, trial, sim, success, range_m, episode_s} on the
    noisy planes (``env``: a noisy-terrain ``BipedEnv``, e.g. ``noisy_env_for``); ``sim`` "mjx" or "bullet"
    (PyBullet's height field). An amplitude of 0 is flat ground for every plane and resolution, so it runs
    once, as plane "flat", with a third simulator, "bullet_plane": PyBullet's plane, which tells how much
    of a PyBullet gap comes from its height-field contact itself. ``hfield_internal_edge``: as in
    ``BulletBiped``."""
    import jax

    if env.config.terrain.kind != "noisy":
        raise ValueError(f"env has terrain {env.config.terrain.kind!r}, expected 'noisy'")
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    dt = env.config.ctrl_dt_s
    n = int(round(metrics.TIME_LIMIT_S / dt))
    if not len(planes) or not len(resolutions_m) or any(not a >= 0 for a in amplitudes_m):
        raise ValueError(f"need planes, resolutions and amplitudes >= 0; got {planes}, {resolutions_m}, {amplitudes_m}")
    cells = [(p, float(r), float(a)) for p in planes for r in resolutions_m for a in amplitudes_m if a > 0]
    if any(a == 0 for a in amplitudes_m):
        cells.insert(0, ("flat", float(resolutions_m[0]), 0.0))
    rows = []
    for plane, res, amp in cells:
        tid = terrain_lib.terrain_id(planes[0] if plane == "flat" else plane, res)
        sims = ("mjx", "bullet", "bullet_plane") if amp == 0 else ("mjx", "bullet")
        for v in speeds_mps:
            for trial in range(trials):
                st = reset(jax.random.PRNGKey(seed + trial), speed_mps=v, ramp_rad=0.0, terrain_id=tid,
                           terrain_amplitude_m=amp)       # PyBullet's height field carries no ramp
                profile = np.asarray(env.terrain_profile(st.info), float)
                for sim in sims:
                    ground = None if sim == "bullet_plane" else {"ground_profile_m": profile,
                                                                 "hfield_internal_edge": hfield_internal_edge}
                    ep = _run_episode(sim, env, st, policy, n, step, ground, goal_m=metrics.GOAL_M)
                    rows.append({"plane": plane, "resolution_m": None if plane == "flat" else res, "amplitude_m": amp,
                                 "speed_mps": float(v), "trial": trial, "sim": sim, **_noisy_result(ep, st, n, dt)})
    return rows


def _noisy_result(ep, reset_state, n_steps, dt) -> dict:
    """The evaluation's noisy-plane scores of one episode (trace = reset state + every step run);
    ``episode_s``: the time it ran, to the goal, the fall or the time limit."""
    x = _held_trace(float(reset_state.pipeline_state.qpos[0]), ep.traj.qpos[:, 0], n_steps)[None]
    term = _terminated_trace(ep, n_steps)[None]
    k = ep.traj.qpos.shape[0]
    return {"success": bool(metrics.goal_success(x, term, n_steps)[0]),
            "range_m": float(metrics.max_range(x, term, n_steps)[0]), "episode_s": k * dt}


def noisy_table(rows) -> str:
    """Markdown: success and mean range per (plane, resolution, amplitude) for each simulator (over speeds
    and trials), the flat control's PyBullet plane, then the totals over the noisy cells."""
    keys = sorted({(r["plane"], r["resolution_m"] or 0.0, r["amplitude_m"]) for r in rows},
                  key=lambda k: (k[0] != "flat", k))
    out = ["| plane | gamma (m) | amplitude (cm) | MJX success | MJX range (m) | PyBullet success | "
           "PyBullet range (m) |", "|---|---|---|---|---|---|---|"]

    def cells(rs, sims=("mjx", "bullet")):
        c = []
        for sim in sims:
            ss = [r for r in rs if r["sim"] == sim]
            c += [f"{np.mean([r['success'] for r in ss]):.2f}", f"{np.mean([r['range_m'] for r in ss]):.2f}"]
        return c
    for plane, res, amp in keys:
        rs = [r for r in rows if (r["plane"], r["resolution_m"] or 0.0, r["amplitude_m"]) == (plane, res, amp)]
        out.append(f"| {plane} | {'' if plane == 'flat' else f'{res:g}'} | {100 * amp:g} | " + " | ".join(cells(rs)) + " |")
        if plane == "flat":
            out.append("| flat, PyBullet's plane | | 0 | | | " + " | ".join(cells(rs, ("bullet_plane",))) + " |")
    noisy = [r for r in rows if r["plane"] != "flat"]
    if noisy:
        out.append("| all noisy cells | | | " + " | ".join(cells(noisy)) + " |")
    return "\n".join(out)


def table(rows) -> str:
    """Markdown: success rate and mean speed error per (speed, ramp) for each simulator."""
    keys = sorted({(r["speed_mps"], r["ramp_deg"]) for r in rows})
    out = ["| speed (m/s) | ramp (deg) | MJX success | MJX speed error (m/s) | PyBullet success | "
           "PyBullet speed error (m/s) |", "|---|---|---|---|---|---|"]
    for v, ramp in keys:
        cells = []
        for sim in ("mjx", "bullet"):
            rs = [r for r in rows if (r["speed_mps"], r["ramp_deg"], r["sim"]) == (v, ramp, sim)]
            cells += [f"{np.mean([r['success'] for r in rs]):.2f}", f"{np.mean([r['speed_error_mps'] for r in rs]):.3f}"]
        out.append(f"| {v:.2f} | {ramp:+.1f} | " + " | ".join(cells) + " |")
    return "\n".join(out)


class CheckpointPolicy:
    """An ``eval.policy.Policy`` (a restored checkpoint, or ``eval.policy.untrained``) as the numpy callable
    ``obs -> action`` this module takes: deterministic action (the eval suite's ``apply_fn``, with the
    observation normaliser), the recurrent carry kept between calls and zeroed on the first step after
    ``reset()``."""

    def __init__(self, policy):
        import jax
        self.policy = policy
        self._fn = jax.jit(policy.apply_fn())
        self.reset()

    def reset(self) -> None:
        self._carry = self.policy.nets.initial_carry(1)
        self._first = True

    def __call__(self, obs) -> np.ndarray:
        import jax.numpy as jnp
        reset = jnp.asarray([self._first])
        self._first = False
        self._carry, action = self._fn(self.policy.normalizer, self.policy.params, self._carry,
                                       jnp.asarray(obs, jnp.float32)[None], reset)
        return np.asarray(action[0], float)


def env_for(policy):
    """The flat-ground / ramp environment the policy was trained in (its ``env_overrides``, terrain "plane")."""
    from mjx_biped.env import BipedEnv, EnvConfig
    return BipedEnv(EnvConfig.build({**policy.env_overrides, "terrain.kind": "plane"}))


def noisy_env_for(policy):
    """The evaluation's noisy-plane environment for the policy (``eval.suite.demo_env_config``: its training
    environment with the noisy ground of per-sphere planes and the noisy demo's durations)."""
    from mjx_biped.env import BipedEnv
    from mjx_biped.eval import suite
    return BipedEnv(suite.demo_env_config(policy, "noisy"))
