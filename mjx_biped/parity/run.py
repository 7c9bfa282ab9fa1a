"""The cross-check report: every scenario in MuJoCo C (the reference), PyBullet and MJX, with summaries,
plots and traces written to one directory (``python -m mjx_biped.parity --out DIR``)."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from mjx_biped import model as model_lib
from mjx_biped.parity import compare, plots, scenarios
from mjx_biped.parity.bullet import BulletBiped
from mjx_biped.parity.mujoco_twin import MujocoBiped, mjx_rollout

# The fall is compared until the first simulator reaches the authors' termination (FACTS.md): beyond it only
# the feet collide, so the torso would sink through the ground in every simulator.
FALL_END_HEIGHT_M = 0.8
FALL_END_PITCH_RAD = 0.98


def model_info(m=None) -> dict:
    """What the numbers depend on: the MJCF's hash and the foot spheres' contact parameters."""
    import hashlib
    m = model_lib.load_model("world") if m is None else m
    g = scenarios.foot_geom_ids(m)
    return {"contact_solref_effective": effective_contact_solref(m),"mjcf": str(model_lib.MODEL_PATH), "mjcf_sha256": hashlib.sha256(model_lib.MODEL_PATH.read_bytes()).hexdigest(),
            "foot_solref": m.geom_solref[g[0]].tolist(), "foot_solimp": m.geom_solimp[g[0]].tolist(),
            "floor_solref": m.geom_solref[0].tolist(),
            "solref_rule": "MuJoCo mixes a contact pair's solref by solmix weights (equal: the mean)"}


def effective_contact_solref(m) -> list:
    """The solref MuJoCo uses for a foot-floor contact (the stand pose, 1 mm into the floor)."""
    import mujoco
    d = mujoco.MjData(m)
    d.qpos[model_lib.ROOT_Z] = model_lib.STANDING_TORSO_HEIGHT_M - 1e-3
    mujoco.mj_forward(m, d)
    if d.ncon == 0:
        raise RuntimeError("no foot contact in the stand pose 1 mm into the floor")
    return d.contact[0].solref.tolist()


def solref_sweep(timeconsts_s) -> list:
    """The contact scenarios (C vs PyBullet) with the foot spheres' solref time constant set to each value:
    how MuJoCo's contact softness moves the gap to Bullet. Rows {timeconst_s, scenario, quantity: max}."""
    rows = []
    for tc in timeconsts_s:
        for make in (lambda: scenarios.stand_pd("world"), lambda: scenarios.stand_pd("none"),
                     lambda: scenarios.fall_forward("none")):
            s = make()
            scenarios.set_foot_solref(s.mj_model, tc)
            trajs, _ = run_closed(s, use_mjx=False)
            n = termination_index(trajs) if s.name.startswith("fall") else trajs[0].qpos.shape[0]
            c = compare.summary(s.mj_model, *[truncate(t, n) for t in trajs])
            a, b = trajs
            row = {"timeconst_s": tc, "effective_solref": effective_contact_solref(s.mj_model), "scenario": s.name,
                   **{k: c["quantities"][k]["max"] for k in ("height_m", "pitch_rad", "x_m", "joints_max_rad")},
                   "settled_height_gap_m": float(a.qpos[-1, model_lib.ROOT_Z] - b.qpos[-1, model_lib.ROOT_Z]),
                   "contact_events": [c["contact"]["events_ref"], c["contact"]["events_other"]]}
            if s.name.startswith("fall"):
                row["termination_s"] = [termination_index([t]) * s.mj_model.opt.timestep for t in trajs]
            rows.append(row)
            print(f"foot solref {tc:.3f} s (contact {row['effective_solref'][0]:.4f} s) {s.name:18s} max |diff| z {row['height_m']:.2e} m, pitch {row['pitch_rad']:.2e} "
                  f"rad, x {row['x_m']:.2e} m, joints {row['joints_max_rad']:.2e} rad", flush=True)
    return rows


def _twins(s):
    return (MujocoBiped(s.torso_actuation, mj_model=s.mj_model), BulletBiped(s.torso_actuation, mj_model=s.mj_model))


def truncate(tr: compare.Trajectory, n: int) -> compare.Trajectory:
    return dataclasses.replace(tr, time_s=tr.time_s[:n], qpos=tr.qpos[:n], qvel=tr.qvel[:n],
                               foot_force_n=tr.foot_force_n[:n], tau_nm=tr.tau_nm[:n])


def termination_index(trajs) -> int:
    """Number of samples up to and including the first one where any trajectory terminates."""
    n = min(t.qpos.shape[0] for t in trajs)
    for t in trajs:
        bad = (t.qpos[:n, model_lib.ROOT_Z] < FALL_END_HEIGHT_M) | \
              (np.abs(t.qpos[:n, model_lib.QPOS_JOINTS.start]) > FALL_END_PITCH_RAD)
        if bad.any():
            n = min(n, int(np.flatnonzero(bad)[0]) + 1)
    return n


def run_open(s: scenarios.OpenLoop, use_mjx: bool):
    mj, bu = _twins(s)
    t0 = time.perf_counter()
    trajs = [compare.run_open_loop(mj, s.qpos0, s.qvel0, s.torques_nm, "mujoco")]
    t1 = time.perf_counter()
    trajs.append(compare.run_open_loop(bu, s.qpos0, s.qvel0, s.torques_nm, "bullet"))
    t2 = time.perf_counter()
    timing = {"mujoco_s": t1 - t0, "bullet_s": t2 - t1}
    if use_mjx:
        q, v, f = mjx_rollout(s.mj_model, s.qpos0, s.qvel0, s.torques_nm)
        trajs.append(compare.Trajectory("mjx", trajs[0].time_s, q, v, f, s.torques_nm))
        timing["mjx_s_incl_compile"] = time.perf_counter() - t2
    bu.close()
    return trajs, timing


def run_closed(s: scenarios.ClosedLoop, use_mjx: bool):
    mj, bu = _twins(s)
    n = int(round(s.duration_s / s.mj_model.opt.timestep))
    t0 = time.perf_counter()
    trajs = [compare.run_closed_loop(mj, s.qpos0, s.qvel0, s.controller, n, "mujoco")]
    t1 = time.perf_counter()
    trajs.append(compare.run_closed_loop(bu, s.qpos0, s.qvel0, s.controller, n, "bullet"))
    t2 = time.perf_counter()
    timing = {"mujoco_s": t1 - t0, "bullet_s": t2 - t1}
    if use_mjx:
        trajs.append(compare.run_mjx_closed_loop(s.mj_model, s.qpos0, s.qvel0, s.controller, n))
        timing["mjx_s_incl_compile"] = time.perf_counter() - t2
    bu.close()
    return trajs, timing


def _record(out_dir: Path, name: str, m, trajs, timing, report: dict, note: str = "") -> None:
    summ = [compare.summary(m, trajs[0], t) for t in trajs[1:]]
    plots.plot_scenario(m, trajs, f"{name}: reference {trajs[0].sim}" + (f" ({note})" if note else ""),
                        out_dir / f"{name}.png")
    arrays = {}
    for t in trajs:
        arrays.update(t.save_arrays(t.sim))
    np.savez_compressed(out_dir / f"{name}.npz", **{k.replace("/", "__"): v for k, v in arrays.items()})
    report[name] = {"note": note, "timing": timing, "comparisons": summ}
    line = ", ".join(f"{c['other']}: joints {c['quantities']['joints_max_rad']['max']:.2e} rad"
                     + (f", z {c['quantities']['height_m']['max']:.2e} m, pitch {c['quantities']['pitch_rad']['max']:.2e}"
                        f" rad, x {c['quantities']['x_m']['max']:.2e} m" if 'height_m' in c['quantities'] else "")
                     for c in summ)
    print(f"{name:24s} max |diff| vs mujoco -> {line}", flush=True)


def run_all(out_dir, use_mjx: bool = True, use_env: bool = True, env_speeds_mps=(0.6, 1.2),
            solref_timeconsts_s=()) -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    report = {"_model": model_info()}
    print(f"model: {report['_model']['mjcf']} sha256 {report['_model']['mjcf_sha256'][:12]}, foot solref "
          f"{report['_model']['foot_solref']}, foot-floor contact solref {report['_model']['contact_solref_effective']}",
          flush=True)
    for s in (scenarios.swing_fixed_root(), scenarios.swing_free("world"), scenarios.swing_free("none")):
        trajs, timing = run_open(s, use_mjx)
        clearance = scenarios.joint_limit_clearance_rad(s.mj_model, trajs[0].qpos)
        _record(out_dir, s.name, s.mj_model, trajs, timing, report,
                f"open loop, no contact, min joint-limit clearance {clearance:.3f} rad")
    stands = {}
    for mode in model_lib.TORSO_ACTUATIONS:
        s = scenarios.stand_pd(mode)
        trajs, timing = run_closed(s, use_mjx)
        stands[mode] = (s, trajs)
        _record(out_dir, s.name, s.mj_model, trajs, timing, report, "closed loop PD hold, contact")
    # open-loop replay of MuJoCo's standing torques
    s0, tr0 = stands["world"]
    rep = scenarios.OpenLoop("stand_replay_world", s0.mj_model, "world", s0.qpos0, s0.qvel0, tr0[0].tau_nm)
    trajs, timing = run_open(rep, use_mjx)
    n = termination_index(trajs)
    _record(out_dir, rep.name, rep.mj_model, [truncate(t, n) for t in trajs], timing, report,
            f"open loop replay of MuJoCo's PD torques, contact, until the first termination at {trajs[0].time_s[n - 1]:.3f} s")
    s = scenarios.fall_forward("none")
    trajs, timing = run_closed(s, use_mjx)
    n = termination_index(trajs)
    _record(out_dir, s.name, s.mj_model, [truncate(t, n) for t in trajs], timing, report,
            f"closed loop, legs PD-held, until the first termination at {trajs[0].time_s[n - 1]:.3f} s")
    if use_env:
        report.update(run_env_episodes(out_dir, env_speeds_mps))
    if solref_timeconsts_s:
        report["_solref_sweep"] = solref_sweep(solref_timeconsts_s)
    if model_info()["mjcf_sha256"] != report["_model"]["mjcf_sha256"]:
        raise RuntimeError(f"{model_lib.MODEL_PATH} changed during the run; its numbers mix two models")
    (out_dir / "summary.json").write_text(json.dumps(report, indent=1))
    return report


def run_env_episodes(out_dir: Path, speeds_mps, episode_s: float = 3.0) -> dict:
    """The scripted ``ReferencePD`` policy through the environment (flat ground, phase 0) in MJX (the env),
    MuJoCo C and PyBullet (``EnvMirror``), compared until the first of them terminates."""
    import jax

    from mjx_biped.env import BipedEnv
    from mjx_biped.parity import envloop

    report = {}
    t0 = time.perf_counter()
    env = BipedEnv(torso_actuation="world", reward_preset="authors")
    reset = jax.jit(env.reset)
    step = jax.jit(env.step)
    print(f"environment built in {time.perf_counter() - t0:.1f} s", flush=True)
    policy = envloop.ReferencePD(env)
    n = int(round(episode_s / env.config.ctrl_dt_s))
    for v in speeds_mps:
        st = reset(jax.random.PRNGKey(0), speed_mps=v, ramp_rad=0.0, phase=0.0)
        t0 = time.perf_counter()
        eps = [envloop.run_twin_episode(env, MujocoBiped("world"), st, policy, n, "mujoco")]
        t1 = time.perf_counter()
        with BulletBiped("world") as bu:
            eps.append(envloop.run_twin_episode(env, bu, st, policy, n, "bullet"))
        t2 = time.perf_counter()
        eps.append(envloop.run_mjx_episode(env, st, policy, n, step_fn=step))
        timing = {"mujoco_s": t1 - t0, "bullet_s": t2 - t1, "mjx_s": time.perf_counter() - t2}
        dt = env.config.ctrl_dt_s
        term = {e.traj.sim: (None if e.terminated_step is None else (e.terminated_step + 1) * dt) for e in eps}
        k = min(e.traj.qpos.shape[0] for e in eps)
        name = f"env_refpd_{v:.1f}mps"
        _record(out_dir, name, env.mj_model, [truncate(e.traj, k) for e in eps], timing, report,
                f"env closed loop, scripted ReferencePD (falls), v_cmd {v} m/s, until the first termination; "
                f"termination (s): {term}")
        report[name]["termination_s"] = term
    return report
