"""Configuration of the walking environment: one frozen dataclass of defaults, validated on construction.

Units are in the field names (``_s``, ``_m``, ``_mps``, ``_deg``, ``_rad``, ``_nm``, ``_n``). Fields that the
paper and the authors' code set differently (FACTS.md) default to ``None`` and are filled from the named
``reward_preset`` ("paper", the default, or "authors"); a value given explicitly wins over the preset.

Differences between the presets (paper -> authors):
  * ankle velocity imitation weight 0.05 -> 0.1;
  * speed reward 0.6 exp(-3 |v - v*|) -> 0.6 exp(-2 |v - v*|);
  * torque penalty sum_j |tau_j| / 1000 -> mean_j |tau_j| / 1000;
  * alive band [0.95, 1.25] m -> [0.98, 1.30] m; termination |pitch| > 0.9 rad, z > 1.25 m, z < 0.75 m ->
    |pitch| > 0.98 rad, z > 1.45 m, z < 0.8 m. (The paper's alive equation also lists -0.5 on (1.25, 1.45],
    which its termination rule z > 1.25 makes unreachable; the paper preset follows the termination rule,
    which the paper states twice.);
  * on termination the paper's r_alive = -100 enters the weighted gait reward ("alive_term"); the authors
    assign the step's whole reward -100 ("assigned");
  * commanded speed per episode U(0, 2) -> U(0.2, 2.2) m/s;
  * RSI start: uniform over the whole cycle -> the first 0.5 s of the reference (start index U{0..499} at 1 kHz).
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Optional

import numpy as np

from mjx_biped import model as model_lib
from mjx_biped import mjx_solver
from mjx_biped import terrain as terrain_lib

REWARD_PRESETS = ("paper", "authors")
TERMINATION_REWARD_MODES = ("alive_term", "assigned")
TORQUE_REDUCTIONS = ("sum", "mean")

_PRESET_VALUES = {
    "paper": dict(
        imitation_vel_weights=(0.15, 0.15, 0.05),
        speed_exp_scale=3.0,
        torque_reduction="sum",
        alive_band_m=(0.95, 1.25),
        terminate_pitch_rad=0.9,
        terminate_height_range_m=(0.75, 1.25),
        termination_reward_mode="alive_term",
        speed_range_mps=(0.0, 2.0),
        rsi_window_s=0.0,
    ),
    "authors": dict(
        imitation_vel_weights=(0.15, 0.15, 0.1),
        speed_exp_scale=2.0,
        torque_reduction="mean",
        alive_band_m=(0.98, 1.30),
        terminate_pitch_rad=0.98,
        terminate_height_range_m=(0.8, 1.45),
        termination_reward_mode="assigned",
        speed_range_mps=(0.2, 2.2),
        rsi_window_s=0.5,
    ),
}


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Defaults of the walking environment (the paper's setup unless a field says otherwise)."""
    # model and control
    torso_actuation: str = "world"           # "world" (external torque on the torso, 7 actions) | "none" (6)
    max_torque_nm: tuple = model_lib.MAX_TORQUE_NM   # JOINT_NAMES order; the torso entry is unused with "none"
    ctrl_dt_s: float = 0.01                  # 100 Hz policy
    sim_dt_s: float = 0.001                  # 1 kHz physics, must equal the MJCF timestep
    torque_filter_gain: float = 0.75         # every substep: tau = gain * target + (1 - gain) * tau_prev
    # episodes
    episode_length_s: float = 3.0            # authors' training length; truncation after this
    reward_preset: str = "paper"
    speed_range_mps: Optional[tuple] = None  # commanded speed ~ U(range) per episode (preset)
    ramp_range_deg: Optional[tuple] = None   # ramp ~ U(range) per episode; default (-5, 5) plane, (0, 0) noisy
    terrain: str = "plane"                   # "plane" (flat / ramps) | "noisy" (height field NP0/NP1)
    noisy_realisation: str = "NP0"         # default noisy plane at reset (terrain="noisy"), overridable per env
    noisy_resolution_m: float = 0.5
    noisy_amplitude_m: float = 0.05
    noisy_contact: str = "planes"            # noisy ground contact: "planes" (per-sphere tangent planes) | "hfield"
    solver_loop: str = "while"               # MJX solver iterations: "while" (MJX's) | "fixed" (mjx_biped.mjx_solver)
    cholesky: str = "xla"                    # MJX's Cholesky solves: "xla" (MJX's) | "unrolled" (mjx_biped.mjx_solver)
    linesearch: str = "scan"                 # MJX's line-search loop: "scan" (MJX's) | "while" (mjx_biped.mjx_solver)
    rsi: bool = True                         # Reference State Initialisation; False: phase 0 every episode
    rsi_window_s: Optional[float] = None     # 0: whole cycle; > 0: start time ~ U(0, window) (preset)
    rsi_root_velocity: str = "zero"          # torso velocity at reset: "zero" (authors) | "command" (v_cmd forward)
    spawn_clearance_m: float = 0.02          # lowest foot point above the ground at reset
    leg_lengths_m: tuple = (model_lib.LEG_LENGTH_M, model_lib.LEG_LENGTH_M)  # generator input (right, left)
    command_knots: int = 1                   # >1: the commanded speed is a per-episode profile of knots ...
    command_knot_dt_s: float = 1.0           # ... every this many seconds, linearly interpolated
    # reward (paper's equations; see the module docstring for the preset differences)
    imitation_decay_alpha: float = 0.0       # w_imitation = 1 - alpha p, w_gait = 1 + alpha p; alpha in [0, 1)
    imitation_reward: bool = True            # False: the PPO baseline (imitation terms logged, not rewarded)
    reference_in_observation: bool = True    # False: reference components of the observation are zeros
    imitation_pos_weights: tuple = (0.75, 0.75, 0.25)   # hip, knee, ankle
    imitation_vel_weights: Optional[tuple] = None       # hip, knee, ankle (preset)
    imitation_pos_exp_scale: float = 5.0
    imitation_vel_exp_scale: float = 0.2
    speed_weight: float = 0.6
    speed_exp_scale: Optional[float] = None
    torque_scale: float = 1e-3
    torque_reduction: Optional[str] = None   # "sum" | "mean" over the actuated joints (preset)
    contact_force_threshold_n: float = 10.0
    swing_clearance_m: float = 0.15
    double_support_gain: float = 2.0
    swing_clearance_gain: float = 20.0
    stance_count_gain: float = 2.0
    alive_reward: float = 0.5
    alive_band_penalty: float = -0.5
    alive_band_m: Optional[tuple] = None     # torso CoM height above the terrain under the torso (preset)
    terminate_pitch_rad: Optional[float] = None
    terminate_height_range_m: Optional[tuple] = None
    termination_reward: float = -100.0
    termination_reward_mode: Optional[str] = None

    def __post_init__(self):
        if self.reward_preset not in REWARD_PRESETS:
            raise ValueError(f"reward_preset={self.reward_preset!r} is not one of {REWARD_PRESETS}")
        if self.ramp_range_deg is None:
            object.__setattr__(self, "ramp_range_deg", (0.0, 0.0) if self.terrain == "noisy" else (-5.0, 5.0))
        for k, v in _PRESET_VALUES[self.reward_preset].items():
            if getattr(self, k) is None:
                object.__setattr__(self, k, v)
        for k in ("max_torque_nm", "speed_range_mps", "ramp_range_deg", "leg_lengths_m", "imitation_pos_weights",
                  "imitation_vel_weights", "alive_band_m", "terminate_height_range_m"):
            object.__setattr__(self, k, tuple(float(x) for x in np.asarray(getattr(self, k), float).ravel()))
        self._validate()

    def _validate(self):
        def fail(name, got, expected):
            raise ValueError(f"EnvConfig.{name}={got!r}: expected {expected}")

        if self.torso_actuation not in model_lib.TORSO_ACTUATIONS:
            fail("torso_actuation", self.torso_actuation, f"one of {model_lib.TORSO_ACTUATIONS}")
        if self.terrain not in terrain_lib.TERRAIN_KINDS:
            fail("terrain", self.terrain, f"one of {terrain_lib.TERRAIN_KINDS}")
        if len(self.max_torque_nm) != 7:
            fail("max_torque_nm", self.max_torque_nm, "7 values (torso, right hip, knee, ankle, left hip, knee, ankle)")
        if any(not (t > 0 and np.isfinite(t)) for t in self.max_torque_nm):
            fail("max_torque_nm", self.max_torque_nm, "finite torques > 0 N m")
        if not self.sim_dt_s > 0 or not self.ctrl_dt_s >= self.sim_dt_s:
            fail("ctrl_dt_s", (self.ctrl_dt_s, self.sim_dt_s), "ctrl_dt_s >= sim_dt_s > 0")
        ratio = self.ctrl_dt_s / self.sim_dt_s
        if abs(ratio - round(ratio)) > 1e-6:
            fail("ctrl_dt_s", self.ctrl_dt_s, f"an integer multiple of sim_dt_s={self.sim_dt_s}")
        if not 0.0 < self.torque_filter_gain <= 1.0:
            fail("torque_filter_gain", self.torque_filter_gain, "a value in (0, 1]")
        if not self.episode_length_s >= self.ctrl_dt_s:
            fail("episode_length_s", self.episode_length_s, f">= ctrl_dt_s={self.ctrl_dt_s}")
        for name in ("speed_range_mps", "ramp_range_deg", "alive_band_m", "terminate_height_range_m"):
            r = getattr(self, name)
            if len(r) != 2 or not r[0] <= r[1]:
                fail(name, r, "a pair (low, high) with low <= high")
        if self.speed_range_mps[0] < 0 or self.speed_range_mps[1] > 3.0:
            fail("speed_range_mps", self.speed_range_mps, "speeds within [0, 3] m/s (the generator's input range)")
        if any(abs(a) > terrain_lib.MAX_RAMP_DEG for a in self.ramp_range_deg):
            fail("ramp_range_deg", self.ramp_range_deg,
                 f"angles within [-{terrain_lib.MAX_RAMP_DEG}, {terrain_lib.MAX_RAMP_DEG}] deg")
        if self.terrain == "noisy" and self.ramp_range_deg != (0.0, 0.0):
            fail("ramp_range_deg", self.ramp_range_deg, "(0, 0) with terrain='noisy' (noisy planes are not tilted)")
        if self.noisy_realisation not in terrain_lib.REALISATIONS:
            fail("noisy_realisation", self.noisy_realisation, f"one of {sorted(terrain_lib.REALISATIONS)}")
        if self.noisy_resolution_m not in terrain_lib.RESOLUTIONS_M:
            fail("noisy_resolution_m", self.noisy_resolution_m, f"one of {terrain_lib.RESOLUTIONS_M}")
        if self.noisy_contact not in terrain_lib.NOISY_CONTACTS:
            fail("noisy_contact", self.noisy_contact, f"one of {terrain_lib.NOISY_CONTACTS} (see mjx_biped.terrain)")
        if self.solver_loop not in mjx_solver.LOOPS:
            fail("solver_loop", self.solver_loop, f"one of {mjx_solver.LOOPS} (see mjx_biped.mjx_solver)")
        if self.cholesky not in mjx_solver.CHOLESKY:
            fail("cholesky", self.cholesky, f"one of {mjx_solver.CHOLESKY} (see mjx_biped.mjx_solver)")
        if self.linesearch not in mjx_solver.LINESEARCH:
            fail("linesearch", self.linesearch, f"one of {mjx_solver.LINESEARCH} (see mjx_biped.mjx_solver)")
        lo, hi = terrain_lib.AMPLITUDE_RANGE_M
        if not lo <= self.noisy_amplitude_m <= hi:
            fail("noisy_amplitude_m", self.noisy_amplitude_m, f"an amplitude in [{lo}, {hi}] m")
        if self.rsi_window_s < 0:
            fail("rsi_window_s", self.rsi_window_s, "0 (whole cycle) or a window > 0 s")
        if self.rsi_root_velocity not in ("zero", "command"):
            fail("rsi_root_velocity", self.rsi_root_velocity, "'zero' or 'command'")
        if not self.spawn_clearance_m >= 0:
            fail("spawn_clearance_m", self.spawn_clearance_m, ">= 0 m")
        if len(self.leg_lengths_m) != 2 or any(not l > 0 for l in self.leg_lengths_m):
            fail("leg_lengths_m", self.leg_lengths_m, "two lengths > 0 m (right, left)")
        if int(self.command_knots) != self.command_knots or self.command_knots < 1:
            fail("command_knots", self.command_knots, "an integer >= 1")
        if not self.command_knot_dt_s > 0:
            fail("command_knot_dt_s", self.command_knot_dt_s, "> 0 s")
        for name in ("imitation_reward", "reference_in_observation", "rsi"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                fail(name, getattr(self, name), "True or False")
        if not 0.0 <= self.imitation_decay_alpha < 1.0:
            fail("imitation_decay_alpha", self.imitation_decay_alpha, "a value in [0, 1)")
        for name in ("imitation_pos_weights", "imitation_vel_weights"):
            w = getattr(self, name)
            if len(w) != 3 or any(x < 0 for x in w):
                fail(name, w, "3 weights >= 0 (hip, knee, ankle)")
        if self.torque_reduction not in TORQUE_REDUCTIONS:
            fail("torque_reduction", self.torque_reduction, f"one of {TORQUE_REDUCTIONS}")
        if self.termination_reward_mode not in TERMINATION_REWARD_MODES:
            fail("termination_reward_mode", self.termination_reward_mode, f"one of {TERMINATION_REWARD_MODES}")
        for name in ("imitation_pos_exp_scale", "imitation_vel_exp_scale", "speed_exp_scale", "torque_scale",
                     "contact_force_threshold_n", "terminate_pitch_rad"):
            if not getattr(self, name) > 0:
                fail(name, getattr(self, name), "> 0")

    @property
    def n_substeps(self) -> int:
        return int(round(self.ctrl_dt_s / self.sim_dt_s))

    @property
    def episode_steps(self) -> int:
        return int(round(self.episode_length_s / self.ctrl_dt_s))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# Fields that may differ between the members of one training program (a population, mjx_biped.ppo.population):
# the environment reads them only in jnp arithmetic and selects (booleans as jnp.where), never in Python control
# flow, shapes or in ``BipedEnv.__init__``, so a member's value can be a traced array. Everything else is static
# configuration: members that differ in it are different programs.
MEMBER_DATA_FIELDS = (
    "imitation_decay_alpha", "imitation_reward", "reference_in_observation", "rsi", "rsi_window_s",
    "imitation_pos_weights", "imitation_vel_weights", "imitation_pos_exp_scale", "imitation_vel_exp_scale",
    "speed_weight", "speed_exp_scale", "torque_scale", "alive_reward", "alive_band_penalty", "alive_band_m",
    "terminate_pitch_rad", "terminate_height_range_m", "termination_reward", "contact_force_threshold_n",
    "swing_clearance_m", "double_support_gain", "swing_clearance_gain", "stance_count_gain",
)


def env_with_member_values(env, values: dict, data_fields):
    """A shallow copy of ``env`` whose ``config`` holds ``values`` (fields of ``data_fields`` only; see
    ``with_member_values``): one population member's numbers inside a program shared by members."""
    bad = sorted(set(values) - set(data_fields))
    if bad:
        raise ValueError(f"fields {bad} are not member data (member-data fields: {tuple(data_fields)})")
    new = copy.copy(env)
    new.config = with_member_values(env.config, values)
    return new


def with_member_values(config, values: dict):
    """A copy of a frozen config dataclass whose fields in ``values`` hold the given (possibly traced) arrays.

    Validation is bypassed on purpose: each member's values were validated when its own config was built; this
    copy only exists while a population's program is traced."""
    new = copy.copy(config)
    for name, v in values.items():
        if not hasattr(config, name):
            raise ValueError(f"{type(config).__name__} has no field {name!r}")
        object.__setattr__(new, name, v)
    return new
