"""SIMBICON (Yin, Loken & van de Panne 2007): the paper's baseline walking controller, as pure JAX functions.

Conventions. Joint angles are the robot's (``mjx_biped.gait.conventions``): hip flexion +, knee flexion -,
ankle dorsiflexion +, torso pitch + = leaning back, all counter-clockwise seen from the robot's right side.
A "world" angle is measured from the world vertical: the swing thigh's world angle is torso pitch + hip
angle. The robot's torso has no actuator (``torso_actuation="none"``, 6 actions): SIMBICON balances it with
the stance hip.

State machine (``fsm_state``): 0 = the right leg swings for ``state_duration_s`` (timed), 1 = the right leg
swings until its foot touches down (normal force above ``contact_force_n``), 2 and 3 = the same for the left
leg; the stance leg is the other one. States 0 / 2 use the ``early_*`` targets, 1 / 3 the ``late_*`` ones.
A trial starts in state 0 when the right ankle is behind the left one, else in state 2.

Control, every substep (1 kHz, through ``BipedEnv.step_feedback``; the state machine, the balance
feedback and the targets change every control step, 10 ms):
  * PD toward the state's targets on every leg joint, ``kp (target - q) - kd qdot``; the swing hip on the
    thigh's world angle, the knees and ankles on their own (relative) angles;
  * the torso: ``tau_torso = kp_torso (torso_target - pitch) - kd_torso pitch_dot`` is applied through the
    stance hip, ``tau_stance_hip = -tau_torso - tau_swing_hip`` (the hips' reaction on the torso is minus
    their sum);
  * balance feedback on the swing hip's world target: ``theta = theta_d + c_d d + c_v v``, ``d`` the
    horizontal distance from the stance ankle to the whole-body centre of mass (m, + = CoM ahead), ``v`` the
    CoM's horizontal velocity (m/s).
Torques are clipped to the model's limits (500 / 300 / 150 N m at hip / knee / ankle; SIMBICON's own limit
is 1000) and pass the environment's torque filter like a policy's.

Parameters: ``SimbiconParams`` (every field with its unit and SIMBICON's walking default, Yin 2007 Table 1 /
FACTS.md). A ``SimbiconTable`` holds one parameter set per commanded speed (CMA-ES optimised,
``mjx_biped.baselines.optimise``) and interpolates linearly between them (clamped outside), so one controller
follows any speed command. Its JSON file (``save`` / ``load``) is what ``eval.py --simbicon`` evaluates.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mjx_biped import ASSETS_DIR
from mjx_biped import model as model_lib

FORMAT = "mjx_biped.simbicon/1"
DEFAULT_PATH = ASSETS_DIR / "baselines" / "simbicon.json"
# joints in JOINT_NAMES order: 0 torso, 1-3 right hip/knee/ankle, 4-6 left
_HIP, _KNEE, _ANKLE = 0, 1, 2
_LEG_START = (1, 4)              # right, left: first joint index of the leg in the 7 joints


@dataclasses.dataclass(frozen=True)
class SimbiconParams:
    """One SIMBICON walking controller (defaults: Yin 2007's walk). Angles in rad (robot convention, module
    doc), durations in s, balance gains ``cd`` in rad/m and ``cv`` in rad/(m/s), PD gains in N m/rad and
    N m s/rad."""
    state_duration_s: float = 0.3
    # states 0 / 2: timed
    early_cd: float = 0.0
    early_cv: float = 0.2
    early_torso_rad: float = 0.0
    early_swing_hip_rad: float = 0.4
    early_swing_knee_rad: float = -1.1
    early_swing_ankle_rad: float = 0.2
    early_stance_knee_rad: float = -0.05
    early_stance_ankle_rad: float = 0.2
    # states 1 / 3: until the swing foot touches down
    late_cd: float = 2.2
    late_cv: float = 0.0
    late_torso_rad: float = 0.0
    late_swing_hip_rad: float = -0.7
    late_swing_knee_rad: float = -0.05
    late_swing_ankle_rad: float = 0.2
    late_stance_knee_rad: float = -0.1
    late_stance_ankle_rad: float = 0.2
    # PD gains (SIMBICON: 300 / 30 on every joint)
    kp_hip: float = 300.0
    kd_hip: float = 30.0
    kp_knee: float = 300.0
    kd_knee: float = 30.0
    kp_ankle: float = 300.0
    kd_ankle: float = 30.0
    kp_torso: float = 300.0
    kd_torso: float = 30.0
    contact_force_n: float = 10.0      # swing foot down: its normal force above this

    def __post_init__(self):
        for f in FIELDS:
            v = getattr(self, f)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"SimbiconParams.{f}={v!r}: expected a finite number")
        if not self.state_duration_s > 0:
            raise ValueError(f"SimbiconParams.state_duration_s={self.state_duration_s}: expected > 0 s")
        for f in FIELDS:
            if f.startswith(("kp_", "kd_")) and getattr(self, f) < 0:
                raise ValueError(f"SimbiconParams.{f}={getattr(self, f)}: expected a gain >= 0")

    def vector(self) -> np.ndarray:
        return np.array([getattr(self, f) for f in FIELDS], np.float64)

    @classmethod
    def from_vector(cls, v) -> "SimbiconParams":
        v = np.asarray(v, np.float64)
        if v.shape != (len(FIELDS),):
            raise ValueError(f"a SIMBICON parameter vector has shape ({len(FIELDS)},), got {v.shape}")
        return cls(**{f: float(x) for f, x in zip(FIELDS, v)})


FIELDS = tuple(f.name for f in dataclasses.fields(SimbiconParams))
_I = {f: i for i, f in enumerate(FIELDS)}
_STATE_TARGETS = ("cd", "cv", "torso_rad", "swing_hip_rad", "swing_knee_rad", "swing_ankle_rad",
                  "stance_knee_rad", "stance_ankle_rad")


@dataclasses.dataclass(frozen=True)
class SimbiconTable:
    """SIMBICON parameter sets at increasing commanded speeds; ``at(speed)`` interpolates linearly (clamped
    outside the range). ``info``: how they were obtained (objective, generations, seed, timings)."""
    speeds_mps: tuple
    params: tuple
    info: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        s = np.asarray(self.speeds_mps, float)
        if s.ndim != 1 or s.size < 1 or len(self.params) != s.size:
            raise ValueError(f"SimbiconTable: {s.size} speeds {list(s)} for {len(self.params)} parameter sets")
        if not np.all(np.isfinite(s)) or np.any(np.diff(s) <= 0):
            raise ValueError(f"SimbiconTable.speeds_mps {list(s)}: expected finite, strictly increasing speeds")
        if not all(isinstance(p, SimbiconParams) for p in self.params):
            raise ValueError("SimbiconTable.params must be SimbiconParams")

    @classmethod
    def default(cls) -> "SimbiconTable":
        """Yin 2007's walking parameters for every speed (not optimised)."""
        return cls((1.0,), (SimbiconParams(),), {"source": "SIMBICON defaults (Yin 2007), not optimised"})

    def arrays(self) -> dict:
        """``{"speeds_mps": [S], "vectors": [S, len(FIELDS)]}`` as float32 arrays (jit arguments)."""
        return {"speeds_mps": jnp.asarray(self.speeds_mps, jnp.float32),
                "vectors": jnp.asarray(np.stack([p.vector() for p in self.params]), jnp.float32)}

    def to_dict(self) -> dict:
        return {"format": FORMAT, "fields": list(FIELDS), "speeds_mps": [float(s) for s in self.speeds_mps],
                "params": [dataclasses.asdict(p) for p in self.params], "info": self.info}

    @classmethod
    def from_dict(cls, d: dict, where: str = "the SIMBICON table") -> "SimbiconTable":
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            got = d.get("format") if isinstance(d, dict) else type(d).__name__
            raise ValueError(f"{where}: format {got!r}, expected {FORMAT!r}")
        for key in ("speeds_mps", "params"):
            if key not in d:
                raise ValueError(f"{where}: missing {key!r}")
        if not isinstance(d["params"], list) or not isinstance(d["speeds_mps"], list):
            raise ValueError(f"{where}: 'speeds_mps' and 'params' must be lists")
        params = []
        for i, p in enumerate(d["params"]):
            if not isinstance(p, dict):
                raise ValueError(f"{where}: params[{i}] is {type(p).__name__}, expected an object")
            unknown = sorted(set(p) - set(FIELDS))
            missing = sorted(set(FIELDS) - set(p))
            if unknown or missing:
                raise ValueError(f"{where}: params[{i}] has unknown fields {unknown} / lacks {missing}")
            try:
                params.append(SimbiconParams(**p))
            except (TypeError, ValueError) as e:
                raise ValueError(f"{where}: params[{i}]: {e}") from e
        try:
            return cls(tuple(float(s) for s in d["speeds_mps"]), tuple(params), dict(d.get("info", {})))
        except (TypeError, ValueError) as e:
            raise ValueError(f"{where}: {e}") from e


def save(table: SimbiconTable, path) -> Path:
    """Write the table as JSON atomically (a temporary file renamed into place)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(table.to_dict(), indent=1) + "\n")
    tmp.replace(path)
    return path


def load(path=DEFAULT_PATH) -> SimbiconTable:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"SIMBICON parameter file {str(path)!r} does not exist (make one with "
                                f"`python -m mjx_biped.baselines.simbicon optimise --out {path}`)")
    try:
        d = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"SIMBICON parameter file {str(path)!r} is not JSON: {e}") from e
    return SimbiconTable.from_dict(d, where=f"SIMBICON parameter file {str(path)!r}")


# ---------------------------------------------------------------------- the controller (pure functions)
class Features(NamedTuple):
    """What the controller reads from the simulator (one robot; world frame, x forward):
    ``q``, ``qd`` the seven joints (``JOINT_NAMES`` order, rad, rad/s); ``com_x_m``, ``com_vx_mps`` the
    whole-body centre of mass; ``ankle_x_m [2]`` (right, left) ankle joint positions; ``force_n [2]`` the
    feet's normal contact forces; ``speed_cmd_mps`` the commanded speed."""
    q: jax.Array
    qd: jax.Array
    com_x_m: jax.Array
    com_vx_mps: jax.Array
    ankle_x_m: jax.Array
    force_n: jax.Array
    speed_cmd_mps: jax.Array


class Fsm(NamedTuple):
    state: jax.Array      # int32, 0..3 (module doc)
    time_s: jax.Array     # time spent in the state


@dataclasses.dataclass(frozen=True)
class BodyConstants:
    """Model constants the feature extraction needs: body masses (robot bodies) and the ankle joints."""
    body_ids: np.ndarray           # robot bodies (all but the world)
    mass_kg: np.ndarray
    ankle_joint_ids: np.ndarray    # right, left

    @classmethod
    def of(cls, mj_model) -> "BodyConstants":
        ids = np.arange(1, mj_model.nbody)
        ankles = np.array([mj_model.joint(n).id for n in ("right_ankle", "left_ankle")])
        return cls(ids, np.asarray(mj_model.body_mass[ids], np.float32), ankles)


def features_from_data(bc: BodyConstants, qpos, qvel, subtree_com, cvel, xipos, xanchor, force_n, speed_cmd_mps):
    """``Features`` of one robot from simulator arrays (MJX ``Data`` fields or MuJoCo C ``MjData`` arrays, so
    the same code serves both). The CoM velocity is the mass-weighted body velocity: ``cvel`` holds each
    body's (angular, linear) velocity at the subtree centre of mass of its root body (the torso, body 1)."""
    xnp = jnp if isinstance(qpos, jax.Array) else np
    ids = bc.body_ids
    root = subtree_com[1]
    ang, lin = cvel[ids, :3], cvel[ids, 3:]
    v_body = lin + xnp.cross(ang, xipos[ids] - root)
    m = bc.mass_kg
    com_v = (m[:, None] * v_body).sum(0) / m.sum()
    j = model_lib.QPOS_JOINTS
    return Features(q=qpos[j], qd=qvel[j], com_x_m=root[0], com_vx_mps=com_v[0],
                    ankle_x_m=xanchor[bc.ankle_joint_ids, 0], force_n=xnp.asarray(force_n),
                    speed_cmd_mps=xnp.asarray(speed_cmd_mps))


def features_from_state(bc: BodyConstants, state) -> Features:
    """``Features`` of one (unbatched) ``BipedEnv`` state."""
    d = state.pipeline_state
    force = jnp.stack([state.metrics["force_right_n"], state.metrics["force_left_n"]])
    return features_from_data(bc, d.qpos, d.qvel, d.subtree_com, d.cvel, d.xipos, d.xanchor, force,
                              state.info["speed_cmd_mps"])


def params_at(table_arrays: dict, speed_mps) -> jax.Array:
    """The parameter vector for ``speed_mps``: linear interpolation in the table (clamped)."""
    s, v = table_arrays["speeds_mps"], table_arrays["vectors"]
    return jax.vmap(lambda col: jnp.interp(speed_mps, s, col), in_axes=1)(v)


def initial_fsm(f: Features) -> Fsm:
    """State 0 (right leg swings) when the right ankle is behind the left one, else state 2."""
    state = jnp.where(f.ankle_x_m[0] <= f.ankle_x_m[1], 0, 2).astype(jnp.int32)
    return Fsm(state, jnp.zeros((), jnp.float32))


def advance_fsm(p: jax.Array, fsm: Fsm, f: Features, dt_s: float) -> Fsm:
    """One control step of the state machine: a timed state ends at the step its time reaches
    ``state_duration_s`` (to half a step: float32 sums of ``dt_s`` fall short of it), a late state when its
    swing foot's normal force exceeds ``contact_force_n``."""
    t = fsm.time_s + dt_s
    swing_right = fsm.state < 2
    swing_force = jnp.where(swing_right, f.force_n[0], f.force_n[1])
    timed = (fsm.state % 2) == 0
    leave = jnp.where(timed, t >= p[_I["state_duration_s"]] - 0.5 * dt_s, swing_force > p[_I["contact_force_n"]])
    state = jnp.where(leave, (fsm.state + 1) % 4, fsm.state)
    return Fsm(state.astype(jnp.int32), jnp.where(leave, 0.0, t).astype(jnp.float32))


def feedback(p: jax.Array, fsm: Fsm, f: Features):
    """The state's torque law as ``BipedEnv.LinearFeedback`` (rows: the 6 leg actuators; columns: the 7
    joints): PD on every leg joint, the swing hip in the world frame with balance feedback, the torso's PD
    torque through the stance hip (module doc)."""
    from mjx_biped.env.biped import LinearFeedback
    late = (fsm.state % 2) == 1
    tgt = {k: jnp.where(late, p[_I["late_" + k]], p[_I["early_" + k]]) for k in _STATE_TARGETS}
    swing_right = fsm.state < 2
    sw0 = jnp.where(swing_right, _LEG_START[0], _LEG_START[1])
    st0 = jnp.where(swing_right, _LEG_START[1], _LEG_START[0])
    stance_ankle_x = jnp.where(swing_right, f.ankle_x_m[1], f.ankle_x_m[0])
    d = f.com_x_m - stance_ankle_x
    swing_hip_world = tgt["swing_hip_rad"] + tgt["cd"] * d + tgt["cv"] * f.com_vx_mps
    eye = jnp.eye(7, dtype=jnp.float32)

    def pd(kp, kd, target, cols):
        """(bias, gain_q, gain_qd) of kp (target - sum(q[cols])) - kd sum(qd[cols])."""
        sel = sum(eye[c] for c in cols)
        return kp * target, -kp * sel, -kd * sel

    kp = lambda j: p[_I["kp_" + j]]
    kd = lambda j: p[_I["kd_" + j]]
    swing_hip = pd(kp("hip"), kd("hip"), swing_hip_world, (0, sw0 + _HIP))
    torso = pd(kp("torso"), kd("torso"), tgt["torso_rad"], (0,))
    stance_hip = tuple(-a - b for a, b in zip(torso, swing_hip))
    rows = [(sw0 + _HIP, swing_hip), (st0 + _HIP, stance_hip),
            (sw0 + _KNEE, pd(kp("knee"), kd("knee"), tgt["swing_knee_rad"], (sw0 + _KNEE,))),
            (sw0 + _ANKLE, pd(kp("ankle"), kd("ankle"), tgt["swing_ankle_rad"], (sw0 + _ANKLE,))),
            (st0 + _KNEE, pd(kp("knee"), kd("knee"), tgt["stance_knee_rad"], (st0 + _KNEE,))),
            (st0 + _ANKLE, pd(kp("ankle"), kd("ankle"), tgt["stance_ankle_rad"], (st0 + _ANKLE,)))]
    # the rows' joints depend on the (traced) swing side: scatter them into actuator order (joint j ->
    # actuator j - 1)
    bias = jnp.zeros((6,), jnp.float32)
    gq = jnp.zeros((6, 7), jnp.float32)
    gqd = jnp.zeros((6, 7), jnp.float32)
    for joint, (b, q, qd) in rows:
        a = joint - 1
        bias, gq, gqd = bias.at[a].set(b), gq.at[a].set(q), gqd.at[a].set(qd)
    return LinearFeedback(bias, gq, gqd)


def control(table_arrays: dict, fsm: Fsm, f: Features, dt_s: float, first) -> tuple[Fsm, object]:
    """One control step of SIMBICON for one robot: (next state machine, ``LinearFeedback``). ``first``
    (bool) restarts the state machine from ``initial_fsm``."""
    p = params_at(table_arrays, f.speed_cmd_mps)
    fsm = jax.tree.map(lambda a, b: jnp.where(first, a, b), initial_fsm(f), advance_fsm(p, fsm, f, dt_s))
    return fsm, feedback(p, fsm, f)


# ---------------------------------------------------------------------- as a policy of the evaluation suite
ENV_OVERRIDES = {"torso_actuation": "none", "reset.rsi": False, "reward.imitation_reward": False}
"""SIMBICON's environment: no torso actuator, trials from phase 0 (right foot strike) at rest, and it is not
trained to imitate the reference (the evaluation reports its imitation error; the criterion does not apply)."""


@dataclasses.dataclass(frozen=True)
class _Nets:
    """The slice of a network description the evaluation rollouts read (sizes, the carry)."""
    action_size: int = 6
    observation_size: int = 0
    config: str = "simbicon"

    def initial_carry(self, batch: int) -> Fsm:
        return Fsm(jnp.zeros((batch,), jnp.int32), jnp.zeros((batch,), jnp.float32))


@dataclasses.dataclass(frozen=True)
class _Config:
    """What the evaluation reads of a training config: name, environment, a dict for the results' metadata."""
    table: SimbiconTable
    name: str = "simbicon"

    @property
    def env_overrides(self) -> dict:
        return dict(ENV_OVERRIDES)

    def to_dict(self) -> dict:
        return {"name": self.name, "env_overrides": self.env_overrides, "simbicon": self.table.to_dict()}


@dataclasses.dataclass(frozen=True)
class SimbiconPolicy:
    """A SIMBICON table as a policy of ``mjx_biped.eval`` (the interface of ``eval.policy.Policy``): its
    action is a ``LinearFeedback`` applied by ``BipedEnv.step_feedback``, its carry the state machine."""
    table: SimbiconTable
    label: str
    source: str
    group: str = "simbicon [torso=none]"
    step: int | None = None
    normalizer: None = None
    env_step = "step_feedback"

    def __post_init__(self):
        from mjx_biped.env import observation as obs_lib
        object.__setattr__(self, "nets", _Nets(observation_size=obs_lib.OBS_SIZE))
        object.__setattr__(self, "config", _Config(self.table))
        object.__setattr__(self, "_bc", BodyConstants.of(model_lib.load_model("none")))
        object.__setattr__(self, "params", self.table.arrays())

    @property
    def env_overrides(self) -> dict:
        return self.config.env_overrides

    @property
    def torso_actuation(self) -> str:
        return ENV_OVERRIDES["torso_actuation"]

    @property
    def arch_key(self) -> tuple:
        """Tables with as many speeds share compiled rollouts (their numbers are arguments)."""
        return ("simbicon", len(self.table.speeds_mps))

    def act_fn(self):
        """``(norm, params, carry, state[B], reset[B]) -> (carry, LinearFeedback[B])`` at the environment's
        control step (``ENV_OVERRIDES`` keep EnvConfig's)."""
        from mjx_biped.env.config import EnvConfig
        dt = EnvConfig().ctrl_dt_s
        bc = self._bc

        def one(params, fsm, state, first):
            return control(params, fsm, features_from_state(bc, state), dt, first > 0)

        return lambda norm, params, carry, state, reset: jax.vmap(one, (None, 0, 0, 0))(params, carry, state, reset)


def as_policy(path=DEFAULT_PATH, label: str | None = None) -> SimbiconPolicy:
    """The SIMBICON table in ``path`` (JSON) as an evaluation policy."""
    table = load(path)
    n = len(table.speeds_mps)
    return SimbiconPolicy(table, label=label or f"CMA-ES SIMBICON ({n} speed{'s' if n > 1 else ''})",
                          source=f"{Path(path).resolve()} ({table.info.get('source', 'SIMBICON table')})")


# ---------------------------------------------------------------------- the same controller on MuJoCo C
def run_mujoco(table: SimbiconTable, qpos0, qvel0, steps: int, speed_mps: float, ramp_rad: float = 0.0) -> dict:
    """SIMBICON driving plain MuJoCo (C) with the controller functions above (``features_from_data``,
    ``control``, jitted once on the CPU): each control step reads the ``MjData`` arrays, and each of its
    1 ms substeps applies ``clip(bias + gain_q q + gain_qd qdot)`` through the torque filter, as
    ``BipedEnv.step_feedback`` does in MJX. Returns the traces ``qpos [steps + 1, 9]``, ``fsm_state [steps]``,
    ``tau_nm [steps, 6]`` (last substep of each control step)."""
    from mjx_biped.env.config import EnvConfig
    from mjx_biped.parity.mujoco_twin import MujocoBiped
    env_cfg = EnvConfig.build(ENV_OVERRIDES)
    ctrl_dt_s, filter_gain = env_cfg.ctrl_dt_s, env_cfg.torque_filter_gain
    sim = MujocoBiped("none", ramp_rad=ramp_rad)
    m, d = sim.mj_model, sim.data
    sim.set_state(np.asarray(qpos0, float), np.asarray(qvel0, float))
    n_sub = int(round(ctrl_dt_s / sim.dt_s))
    bc = BodyConstants.of(m)
    arrays = table.arrays()
    lim = np.asarray(m.actuator_ctrlrange[:, 1], float)
    cpu = jax.devices("cpu")[0]

    @jax.jit
    def step_control(fsm, qpos, qvel, subtree_com, cvel, xipos, xanchor, force, first):
        f = features_from_data(bc, qpos, qvel, subtree_com, cvel, xipos, xanchor, force, jnp.float32(speed_mps))
        return control(arrays, fsm, f, ctrl_dt_s, first)

    fsm = Fsm(jnp.zeros((), jnp.int32), jnp.zeros((), jnp.float32))
    tau = np.zeros(m.nu)
    qs, states, taus = [d.qpos.copy()], [], []
    j = model_lib.QPOS_JOINTS
    for t in range(steps):
        args = [jax.device_put(np.asarray(a, np.float32), cpu) for a in
                (d.qpos, d.qvel, d.subtree_com, d.cvel, d.xipos, d.xanchor, sim.foot_forces())]
        fsm, fb = step_control(fsm, *args, t == 0)
        bias, gq, gqd = (np.asarray(a, float) for a in fb)
        for _ in range(n_sub):
            target = np.clip(bias + gq @ d.qpos[j] + gqd @ d.qvel[j], -lim, lim)
            tau = filter_gain * target + (1.0 - filter_gain) * tau
            sim.step(tau)
        qs.append(d.qpos.copy())
        states.append(int(fsm.state))
        taus.append(tau.copy())
    return {"qpos": np.array(qs), "fsm_state": np.array(states), "tau_nm": np.array(taus)}


# ---------------------------------------------------------------------- command line
def _history_figure(table: SimbiconTable, path) -> Path:
    """The CMA-ES searches' best and mean objective per generation, one line per speed (PNG)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    hist = table.info["history"]
    gens = [h["generation"] for h in hist]
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, s in enumerate(table.speeds_mps):
        line, = ax.plot(gens, [h["best"][i] for h in hist], label=f"{s:.2f} m/s best")
        ax.plot(gens, [h["mean"][i] for h in hist], ls=":", color=line.get_color())
    ax.set_yscale("log")
    ax.set_xlabel("generation")
    ax.set_ylabel("objective (lower is better)")
    ax.set_title("CMA-ES on SIMBICON: best (solid) and mean (dotted) candidate per generation", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    import argparse
    import sys
    from mjx_biped.baselines import optimise as opt
    from mjx_biped.baselines import simbicon as lib     # the package's module, also under ``python -m``
    from mjx_biped.provenance import check_not_shipped, default_output

    d = opt.OptimiseConfig()
    p = argparse.ArgumentParser(prog="python -m mjx_biped.baselines.simbicon",
                                description="SIMBICON baseline: CMA-ES optimisation of its parameters per speed.")
    sub = p.add_subparsers(dest="cmd", required=True)
    o = sub.add_parser("optimise", help="CMA-ES per commanded speed (mjx_biped/baselines/optimise.py)")
    o.add_argument("--speeds", type=float, nargs="+", default=list(d.speeds_mps), help="commanded speeds, m/s")
    o.add_argument("--generations", type=int, default=d.generations)
    o.add_argument("--population", type=int, default=d.population_size, help="candidates per generation and speed")
    o.add_argument("--trials", type=int, default=d.trials, help="rollouts per candidate, on ramps stratified over -5..5 deg")
    o.add_argument("--horizon-s", type=float, default=d.horizon_s)
    o.add_argument("--sigma", type=float, default=d.sigma_init, help="initial CMA-ES step, in field scales")
    o.add_argument("--seed", type=int, default=d.seed)
    o.add_argument("--out", help="output JSON (default runs/baselines/simbicon-<UTC time>.json)")
    o.add_argument("--replace-shipped", action="store_true", help=f"allow replacing the shipped {DEFAULT_PATH.name}")
    o.add_argument("--figure", help="objective history PNG (default: beside --out, <stem>_history.png)")
    s = sub.add_parser("show", help="print a parameter file")
    s.add_argument("path", nargs="?", default=str(DEFAULT_PATH))
    args = p.parse_args(argv)
    try:
        if args.cmd == "show":
            table = lib.load(args.path)
            print(f"{args.path}: {table.info.get('source', '')}")
            print("field".ljust(24) + "".join(f"{s:>9.2f}" for s in table.speeds_mps) + "   m/s")
            for f in FIELDS:
                print(f.ljust(24) + "".join(f"{getattr(q, f):9.3f}" for q in table.params))
            for v in table.info.get("validation", []):
                print(f"{v['speed_mps']:.2f} m/s: kept {v['kept']}, validation objective "
                      f"{v[v['kept']]['objective']:.3f} (defaults {v['default']['objective']:.3f})")
            return 0
        cfg = opt.OptimiseConfig(speeds_mps=tuple(args.speeds), generations=args.generations,
                                 population_size=args.population, trials=args.trials, horizon_s=args.horizon_s,
                                 sigma_init=args.sigma, seed=args.seed)
        out = check_not_shipped(args.out or default_output("baselines/simbicon", ".json"), args.replace_shipped)
    except (ValueError, FileNotFoundError, FileExistsError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    table = opt.optimise(cfg)
    lib.save(table, out)
    print(f"wrote {out}\nevaluate it: python eval.py --simbicon {out}")
    try:
        print(f"wrote {lib._history_figure(table, args.figure or out.with_name(out.stem + '_history.png'))}")
    except ImportError as e:                       # matplotlib missing: the table is written all the same
        print(f"no history figure ({e})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
