"""Run the same scenario in several simulators and measure how far they drift apart.

A ``Trajectory`` holds, after every 1 ms step: ``time_s [T]``, ``qpos [T, nq]``, ``qvel [T, nv]``,
``foot_force_n [T, 2]`` (normal force on the right / left foot) and the torques applied ``tau_nm [T, nu]``.
Quantities compared (``QUANTITIES``; for the full biped): forward position x (m, torso CoM), torso height z
(m, torso CoM), torso pitch (rad), the six leg joint angles (rad), and contact timing (the times a foot
becomes loaded / unloaded at ``LOADED_THRESHOLD_N``, the environment's 10 N). For a model without the
planar root (``scenarios.fixed_root_model``) only the joint angles are compared.
``divergence(ref, other)``: |other - ref| over time per quantity; ``summary`` reduces it to max / final /
RMS and the first time each error exceeds a stated threshold; ``contact_timing`` pairs events.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from mjx_biped import model as model_lib

LOADED_THRESHOLD_N = 10.0
# "diverged" thresholds for the time-to-divergence figure (a visible difference, not a tolerance)
DIVERGED_M = 0.02
DIVERGED_RAD = 0.05


@dataclasses.dataclass
class Trajectory:
    sim: str
    time_s: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    foot_force_n: np.ndarray
    tau_nm: np.ndarray

    def save_arrays(self, prefix: str) -> dict:
        return {f"{prefix}/{k}": getattr(self, k) for k in ("time_s", "qpos", "qvel", "foot_force_n", "tau_nm")}


def _traj(sim_name, dt_s, qpos, qvel, force, tau) -> Trajectory:
    qpos = np.asarray(qpos)
    return Trajectory(sim_name, dt_s * np.arange(1, qpos.shape[0] + 1), qpos, np.asarray(qvel), np.asarray(force),
                      np.asarray(tau))


def run_open_loop(sim, qpos0, qvel0, torques_nm, name: str) -> Trajectory:
    """Step a twin (``MujocoBiped`` / ``BulletBiped``) through ``torques_nm [T, nu]`` from (qpos0, qvel0)."""
    sim.set_state(qpos0, qvel0)
    qs, vs, fs = [], [], []
    for tau in torques_nm:
        sim.step(tau)
        q, v = sim.state()
        qs.append(q), vs.append(v), fs.append(sim.foot_forces())
    return _traj(name, sim.dt_s, qs, vs, fs, torques_nm)


def run_closed_loop(sim, qpos0, qvel0, controller, n_steps: int, name: str) -> Trajectory:
    """Step a twin for ``n_steps`` with ``tau = controller(qpos, qvel)`` from its own state every step."""
    sim.set_state(qpos0, qvel0)
    q, v = sim.state()
    qs, vs, fs, ts = [], [], [], []
    for _ in range(n_steps):
        tau = np.asarray(controller(q, v))
        sim.step(tau)
        q, v = sim.state()
        qs.append(q), vs.append(v), fs.append(sim.foot_forces()), ts.append(tau)
    return _traj(name, sim.dt_s, qs, vs, fs, ts)


def run_mjx_closed_loop(mj_model, qpos0, qvel0, controller, n_steps: int, name: str = "mjx") -> Trajectory:
    """The closed loop of ``run_closed_loop`` in MJX; ``controller`` must be a ``scenarios.PDHold``."""
    from mjx_biped.parity.mujoco_twin import mjx_pd_rollout
    from mjx_biped.parity.scenarios import PDHold

    if not isinstance(controller, PDHold):
        raise TypeError(f"MJX closed loops take a scenarios.PDHold, got {type(controller).__name__}")
    q, v, f, t = mjx_pd_rollout(mj_model, qpos0, qvel0, controller, n_steps)
    return _traj(name, float(mj_model.opt.timestep), q, v, f, t)


# ------------------------------------------------------------------------------------------- divergence
def quantities(m: mujoco.MjModel) -> dict:
    """name -> (qpos index, unit) of the compared quantities of model ``m``."""
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in range(m.njnt)]
    out = {}
    if "root_x" in names:
        out["x_m"] = (int(m.jnt_qposadr[names.index("root_x")]), "m")
        out["height_m"] = (int(m.jnt_qposadr[names.index("root_z")]), "m")
        out["pitch_rad"] = (int(m.jnt_qposadr[names.index("torso")]), "rad")
    for jn in model_lib.JOINT_NAMES[1:]:
        if jn in names:
            out[f"{jn}_rad"] = (int(m.jnt_qposadr[names.index(jn)]), "rad")
    return out


def divergence(m: mujoco.MjModel, ref: Trajectory, other: Trajectory) -> dict:
    """|other - ref| over time ``[T]`` per quantity (over the common length), plus ``joints_max_rad``, the
    largest leg-joint error at each time."""
    n = min(ref.qpos.shape[0], other.qpos.shape[0])
    out = {}
    for name, (i, _) in quantities(m).items():
        out[name] = np.abs(other.qpos[:n, i] - ref.qpos[:n, i])
    legs = [out[k] for k in out if k.endswith("_rad") and k != "pitch_rad"]
    out["joints_max_rad"] = np.max(np.stack(legs), axis=0)
    return out


def first_exceeding_s(err, time_s, threshold) -> float | None:
    idx = np.flatnonzero(err > threshold)
    return float(time_s[idx[0]]) if idx.size else None


def contact_events(force_n, time_s, threshold_n: float = LOADED_THRESHOLD_N) -> list[dict]:
    """Loading / unloading events of each foot: [{foot, kind ("touchdown" | "liftoff"), time_s}]. The feet
    count as unloaded before the first sample, so a foot loaded on the first step has a touchdown there."""
    out = []
    for side, foot in enumerate(("right", "left")):
        loaded = np.concatenate([[False], force_n[:, side] >= threshold_n])
        for c in np.flatnonzero(np.diff(loaded.astype(int))):
            out.append({"foot": foot, "kind": "touchdown" if loaded[c + 1] else "liftoff",
                        "time_s": float(time_s[c])})
    return out


CONTACT_PAIR_WINDOW_S = 0.05


def contact_timing(ref: Trajectory, other: Trajectory, threshold_n: float = LOADED_THRESHOLD_N,
                   window_s: float = CONTACT_PAIR_WINDOW_S) -> dict:
    """Pair each of ``ref``'s contact events with the nearest unpaired event of the same foot and kind in
    ``other`` no more than ``window_s`` away: time offsets (s, other - ref), unmatched counts, and the
    fraction of time both agree on each foot's loaded state."""
    n = min(ref.time_s.size, other.time_s.size)
    ea = contact_events(ref.foot_force_n[:n], ref.time_s[:n], threshold_n)
    eb = contact_events(other.foot_force_n[:n], other.time_s[:n], threshold_n)
    pairs, used = [], set()
    for e in ea:
        cands = [(abs(f["time_s"] - e["time_s"]), k) for k, f in enumerate(eb)
                 if f["foot"] == e["foot"] and f["kind"] == e["kind"] and k not in used
                 and abs(f["time_s"] - e["time_s"]) <= window_s]
        if cands:
            _, k = min(cands)
            used.add(k)
            pairs.append({**e, "offset_s": eb[k]["time_s"] - e["time_s"]})
    agree = (ref.foot_force_n[:n] >= threshold_n) == (other.foot_force_n[:n] >= threshold_n)
    return {"events_ref": len(ea), "events_other": len(eb), "pairs": pairs,
            "unmatched_ref": len(ea) - len(pairs), "unmatched_other": len(eb) - len(used),
            "max_abs_offset_s": max((abs(p["offset_s"]) for p in pairs), default=None),
            "loaded_state_agreement": [float(np.mean(agree[:, 0])), float(np.mean(agree[:, 1]))]}


def summary(m: mujoco.MjModel, ref: Trajectory, other: Trajectory) -> dict:
    """Per quantity: max, final and RMS |error| and the first time it exceeds the divergence threshold; the
    contact timing; and the mean foot forces (N) of both over the run."""
    div = divergence(m, ref, other)
    t = ref.time_s[:div["joints_max_rad"].size]
    out = {"ref": ref.sim, "other": other.sim, "duration_s": float(t[-1]), "quantities": {}}
    for name, err in div.items():
        thr = DIVERGED_M if name.endswith("_m") else DIVERGED_RAD
        out["quantities"][name] = {"max": float(err.max()), "final": float(err[-1]),
                                   "rms": float(np.sqrt(np.mean(err ** 2))),
                                   "t_exceeds_s": first_exceeding_s(err, t, thr), "threshold": thr}
    out["contact"] = contact_timing(ref, other)
    out["mean_foot_force_n"] = {ref.sim: ref.foot_force_n.mean(0).tolist(), other.sim: other.foot_force_n.mean(0).tolist()}
    return out
