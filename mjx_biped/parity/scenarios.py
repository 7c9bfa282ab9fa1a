"""The cross-check scenarios: model variants, initial states, torque sequences and the PD hold.

Open loop (the same torque sequence in every simulator):
  * ``swing_fixed_root``: the torso welded 2 m above the ground (root joints removed), gravity on, smooth
    random leg torques for 0.5 s; the legs swing as driven pendulums, no contact, joints stay >= 0.1 rad
    inside their limits (checked), so only the articulated-body dynamics and the integrator are compared.
  * ``swing_free``: the whole robot (planar root free) 3 m above the ground, falling freely, smooth random
    torques on every actuated joint for 0.5 s (no contact, limits avoided).
  * ``stand_replay``: the torques that the PD hold produced in MuJoCo while standing, replayed in the others
    (contact, open loop; shows how fast an open-loop contact trajectory drifts apart).
Closed loop (the same controller, each simulator fed back its own state):
  * ``stand_pd``: standing on flat ground from the "stand" pose dropped from 2 cm, PD hold of every actuated
    joint at that pose for 2 s.
  * ``fall_forward``: leaning forward 0.2 rad about the feet (feet flat), the leg joints PD-held, no torso
    torque: the rigid robot tips over its toes and falls; 1.2 s.
Torques are in actuator order (N m); ``PDHold`` works on numpy and jax.numpy arrays alike.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from mjx_biped import model as model_lib

# PD gains of the hold, per joint kind. Not SIMBICON's kp 300 / kd 30 (FACTS.md), measured unsuitable here:
#  * kp: with 300 N m/rad the two ankles and the world torso torque give ~900 N m/rad against a toppling
#    stiffness m g h ~ 90 kg x 9.81 x 1.0 m ~ 880 N m/rad, so the standing pose is (marginally) unstable; MuJoCo
#    tips over backwards in ~6 s from the landing's perturbation, Bullet stays at its exact equilibrium.
#    1000 N m/rad makes it stable.
#  * kd: the 1 kHz explicit damping term is stable only if kd dt / I < 2; a free foot has
#    I ~ 0.012 kg m^2 about the ankle, so kd 30 (ratio 2.5) chatters whenever a foot unloads. Ankle kd 10
#    (ratio 0.8); the heavier proximal joints take more.
PD_KP_NM_PER_RAD = {"torso": 1000.0, "hip": 1000.0, "knee": 1000.0, "ankle": 1000.0}
PD_KD_NMS_PER_RAD = {"torso": 100.0, "hip": 50.0, "knee": 30.0, "ankle": 10.0}
FIXED_ROOT_HEIGHT_M = 2.0
FREE_SWING_HEIGHT_M = 3.0
SWING_DURATION_S = 0.5
SWING_KNOT_DT_S = 0.05
LIMIT_MARGIN_RAD = 0.1
STAND_DROP_M = 0.02
FALL_LEAN_RAD = 0.2


def foot_geom_ids(m: mujoco.MjModel) -> np.ndarray:
    return np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for side in model_lib.FOOT_CONTACT_GEOMS
                     for g in side])


def set_foot_solref(m: mujoco.MjModel, timeconst_s: float, dampratio: float = 1.0) -> mujoco.MjModel:
    """Set the foot spheres' contact ``solref`` (MuJoCo's contact softness; PyBullet has no such knob) in
    place, for the sensitivity sweep; returns ``m``."""
    if not timeconst_s >= 2 * m.opt.timestep:
        raise ValueError(f"solref time constant {timeconst_s} s must be >= 2 timesteps ({2 * m.opt.timestep} s)")
    m.geom_solref[foot_geom_ids(m)] = [timeconst_s, dampratio]
    return m


def fixed_root_model(torso_actuation: str = "world") -> mujoco.MjModel:
    """The biped with its torso welded to the world ``FIXED_ROOT_HEIGHT_M`` above the ground (no root joints,
    no torso actuator): qpos = the six leg joints."""
    spec = model_lib.build_spec("none")
    for j in ("root_x", "root_z", "torso"):
        spec.delete(spec.joint(j))
    for k in list(spec.keys):
        spec.delete(k)
    spec.body("torso").pos = [0.0, 0.0, FIXED_ROOT_HEIGHT_M]
    return spec.compile()


def mid_range_pose(m: mujoco.MjModel) -> np.ndarray:
    """qpos at the middle of every limited joint's range (0 for unlimited ones)."""
    q = np.zeros(m.nq)
    for j in range(m.njnt):
        if m.jnt_limited[j]:
            q[m.jnt_qposadr[j]] = m.jnt_range[j].mean()
    return q


def smooth_random_torques(rng: np.random.Generator, amplitude_nm, n_steps: int, dt_s: float,
                          knot_dt_s: float = SWING_KNOT_DT_S) -> np.ndarray:
    """``[n_steps, nu]`` torques: uniform random knots in [-amplitude, amplitude] every ``knot_dt_s``,
    linearly interpolated (piecewise linear, continuous)."""
    amplitude_nm = np.asarray(amplitude_nm, float)
    t = np.arange(n_steps) * dt_s
    t_knots = np.arange(0.0, t[-1] + knot_dt_s + 1e-12, knot_dt_s)
    knots = rng.uniform(-1.0, 1.0, (t_knots.size, amplitude_nm.size)) * amplitude_nm
    return np.stack([np.interp(t, t_knots, knots[:, k]) for k in range(amplitude_nm.size)], axis=1)


# Swing amplitudes (N m) per joint kind, chosen so the motion is large (tenths of a radian) yet stays
# LIMIT_MARGIN_RAD inside the joint limits: the distal joints carry little inertia.
_SWING_AMPLITUDE_NM = {"torso": 1.0, "hip": 1.4, "knee": 0.7, "ankle": 0.035}
_SWING_AMPLITUDE_FIXED_NM = {"hip": 12.0, "knee": 5.0, "ankle": 0.25}
# fixed-root start pose (hip, knee, ankle, both legs) and its gravity-compensating torque
_FIXED_ROOT_POSE_RAD = (0.3, -0.7, -0.5)


def _amplitudes(m, table):
    out = []
    for a in range(m.nu):
        out.append(table[_joint_kind(m, m.actuator_trnid[a, 0])])
    return np.asarray(out)


@dataclasses.dataclass(frozen=True)
class OpenLoop:
    name: str
    mj_model: mujoco.MjModel
    torso_actuation: str
    qpos0: np.ndarray
    qvel0: np.ndarray
    torques_nm: np.ndarray           # [T, nu]


def gravity_torque(m: mujoco.MjModel, qpos) -> np.ndarray:
    """Actuator torques (N m) that balance gravity at rest at ``qpos`` (MuJoCo's ``qfrc_bias`` at qvel = 0)."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    return d.qfrc_bias[m.jnt_dofadr[m.actuator_trnid[:, 0]]].copy()


def swing_fixed_root(seed: int = 0) -> OpenLoop:
    """Legs hanging from the welded torso: the torque holding the start pose against gravity (a constant)
    plus smooth random torques."""
    m = fixed_root_model()
    n = int(round(SWING_DURATION_S / m.opt.timestep))
    q0 = np.tile(_FIXED_ROOT_POSE_RAD, 2).astype(float)
    taus = gravity_torque(m, q0) + smooth_random_torques(np.random.default_rng(seed),
                                                         _amplitudes(m, _SWING_AMPLITUDE_FIXED_NM), n, m.opt.timestep)
    return OpenLoop("swing_fixed_root", m, "none", q0, np.zeros(m.nv), taus)


def swing_free(torso_actuation: str = "world", seed: int = 0) -> OpenLoop:
    m = model_lib.load_model(torso_actuation)
    n = int(round(SWING_DURATION_S / m.opt.timestep))
    q0 = mid_range_pose(m)
    q0[model_lib.QPOS_JOINTS.start] = 0.0
    q0[model_lib.ROOT_Z] = FREE_SWING_HEIGHT_M
    taus = smooth_random_torques(np.random.default_rng(seed), _amplitudes(m, _SWING_AMPLITUDE_NM), n, m.opt.timestep)
    return OpenLoop(f"swing_free_{torso_actuation}", m, torso_actuation, q0, np.zeros(m.nv), taus)


def joint_limit_clearance_rad(m: mujoco.MjModel, qpos_traj) -> float:
    """Smallest distance (rad or m) of any limited joint to its limit over a trajectory ``[T, nq]``."""
    qpos_traj = np.atleast_2d(qpos_traj)
    out = np.inf
    for j in range(m.njnt):
        if m.jnt_limited[j]:
            q = qpos_traj[:, m.jnt_qposadr[j]]
            out = min(out, float(np.min(q - m.jnt_range[j, 0])), float(np.min(m.jnt_range[j, 1] - q)))
    return out


# ---------------------------------------------------------------------------------------------- closed loop
def _joint_kind(m, j) -> str:
    return mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j).split("_")[-1]


class PDHold:
    """tau = clip(kp (q_target - q) - kd qdot, ctrlrange) on the actuated joints (actuator order); gains are
    scalars or dicts by joint kind ("torso", "hip", "knee", "ankle")."""

    def __init__(self, m: mujoco.MjModel, qpos_target, kp=PD_KP_NM_PER_RAD, kd=PD_KD_NMS_PER_RAD,
                 passive_joints: tuple[str, ...] = ()):
        jids = m.actuator_trnid[:, 0]
        self.qadr = np.asarray(m.jnt_qposadr[jids])
        self.dadr = np.asarray(m.jnt_dofadr[jids])
        self.target = np.asarray(qpos_target, float)[self.qadr]
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in jids]
        unknown = set(passive_joints) - set(names)
        if unknown:
            raise ValueError(f"passive_joints {sorted(unknown)} are not actuated joints {names}")
        self.gain = np.array([0.0 if n in passive_joints else 1.0 for n in names])
        per = lambda g: np.array([g[_joint_kind(m, j)] if isinstance(g, dict) else float(g) for j in jids])
        self.kp, self.kd = per(kp), per(kd)
        self.lo, self.hi = m.actuator_ctrlrange[:, 0].copy(), m.actuator_ctrlrange[:, 1].copy()

    def __call__(self, qpos, qvel, xp=np):
        tau = self.kp * (self.target - qpos[self.qadr]) - self.kd * qvel[self.dadr]
        return xp.clip(self.gain * tau, self.lo, self.hi)


@dataclasses.dataclass(frozen=True)
class ClosedLoop:
    name: str
    mj_model: mujoco.MjModel
    torso_actuation: str
    qpos0: np.ndarray
    qvel0: np.ndarray
    controller: PDHold
    duration_s: float


def _on_ground(m: mujoco.MjModel, qpos, clearance_m: float) -> np.ndarray:
    """qpos with the root height set so that the lowest foot sphere is ``clearance_m`` above z = 0."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    d.qpos[model_lib.ROOT_Z] = 0.0
    mujoco.mj_kinematics(m, d)
    spheres = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for side in model_lib.FOOT_CONTACT_GEOMS for g in side]
    low = np.min(d.geom_xpos[spheres, 2] - m.geom_size[spheres, 0])
    q = np.array(qpos, float)
    q[model_lib.ROOT_Z] = clearance_m - low
    return q


def stand_pd(torso_actuation: str = "world", duration_s: float = 2.0) -> ClosedLoop:
    m = model_lib.load_model(torso_actuation)
    q0 = _on_ground(m, np.zeros(m.nq), STAND_DROP_M)
    return ClosedLoop(f"stand_pd_{torso_actuation}", m, torso_actuation, q0, np.zeros(m.nv), PDHold(m, q0),
                      duration_s)


def fall_forward(torso_actuation: str = "world", duration_s: float = 1.2) -> ClosedLoop:
    m = model_lib.load_model(torso_actuation)
    q = np.zeros(m.nq)
    i = model_lib.QPOS_JOINTS.start
    q[i] = -FALL_LEAN_RAD                                     # pitch < 0: leaning forward
    q[i + 3] = q[i + 6] = FALL_LEAN_RAD                        # ankles: feet flat on the ground
    q0 = _on_ground(m, q, 0.0)
    passive = ("torso",) if torso_actuation == "world" else ()
    return ClosedLoop(f"fall_forward_{torso_actuation}", m, torso_actuation, q0, np.zeros(m.nv),
                      PDHold(m, q0, passive_joints=passive), duration_s)
