"""Configuration of the walking environment: a frozen dataclass of defaults in small groups, validated on
construction.

Layout (paths as ``mjx_biped.config_tree`` names them): model, control and episode fields at the top
(``ctrl_dt_s``, ``torso_actuation``, ...); ``command`` (the commanded speed), ``terrain`` (plane / ramps / noisy
planes), ``reset`` (reference state initialisation), ``reward`` (the reward terms and the termination rule that
gives the alive term), ``solver`` (MJX's constraint-solver loops). Build one with
``EnvConfig.build({"reward.speed_weight": 1.0, "terrain.kind": "noisy"})`` (or ``mjx_biped.envs.make_config``);
the field names of the flat layout used before the groups (``EnvConfig.ALIASES``: ``speed_weight``, ``terrain``,
``command_knots``, ...) are still accepted, so training configs saved with them load unchanged.

Units are in the field names (``_s``, ``_m``, ``_mps``, ``_deg``, ``_rad``, ``_nm``, ``_n``). Fields that the
paper and the authors' code set differently (FACTS.md) default to ``None`` and are filled from the named
``reward_preset`` ("paper", the default, or "authors"); a value given explicitly wins over the preset.

Differences between the presets (paper -> authors):
  * ankle velocity imitation weight 0.05 -> 0.1;
  * speed reward 0.6 exp(-3 |v - v*|) -> 0.6 exp(-2 |v - v*|);
  * contact term weight 1 (the paper's equation has none) -> 0.6;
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

from mjx_biped import config_tree
from mjx_biped import model as model_lib
from mjx_biped import mjx_solver
from mjx_biped import terrain as terrain_lib

REWARD_PRESETS = ("paper", "authors")
TERMINATION_REWARD_MODES = ("alive_term", "assigned")
TORQUE_REDUCTIONS = ("sum", "mean")

_PRESET_VALUES = {
    "paper": {
        "reward.imitation_vel_weights": (0.15, 0.15, 0.05),
        "reward.speed_exp_scale": 3.0,
        "reward.contact_weight": 1.0,
        "reward.torque_reduction": "sum",
        "reward.alive_band_m": (0.95, 1.25),
        "reward.terminate_pitch_rad": 0.9,
        "reward.terminate_height_range_m": (0.75, 1.25),
        "reward.termination_reward_mode": "alive_term",
        "command.speed_range_mps": (0.0, 2.0),
        "reset.rsi_window_s": 0.0,
    },
    "authors": {
        "reward.imitation_vel_weights": (0.15, 0.15, 0.1),
        "reward.speed_exp_scale": 2.0,
        "reward.contact_weight": 0.6,
        "reward.torque_reduction": "mean",
        "reward.alive_band_m": (0.98, 1.30),
        "reward.terminate_pitch_rad": 0.98,
        "reward.terminate_height_range_m": (0.8, 1.45),
        "reward.termination_reward_mode": "assigned",
        "command.speed_range_mps": (0.2, 2.2),
        "reset.rsi_window_s": 0.5,
    },
}


@dataclasses.dataclass(frozen=True)
class CommandConfig:
    """The commanded forward speed of an episode."""
    speed_range_mps: Optional[tuple] = None  # commanded speed ~ U(range) per episode (preset)
    knots: int = 1                           # >1: the commanded speed is a per-episode profile of knots ...
    knot_dt_s: float = 1.0                   # ... every this many seconds, linearly interpolated


@dataclasses.dataclass(frozen=True)
class TerrainConfig:
    """The ground: a plane tilted per episode (ramps) or the noisy planes (height field NP0 / NP1).

    Rough-ground training (not in the paper, off by default): with ``kind="noisy"``, the "planes" contact and
    ``rough_fraction`` p > 0, each episode is drawn at reset on a training realisation (``terrain.
    TRAINING_REALISATIONS``, never NP0 / NP1), at a resolution ~ U{0.25, 0.5, 1, 2 m} and an amplitude ~
    U(``rough_amplitude_range_m``), with probability p, and otherwise on the paper's ground (amplitude 0, a
    ramp ~ U(``ramp_range_deg``), default (-5, 5) deg there). Explicit ``terrain_id`` / ``terrain_amplitude_m``
    at reset (the evaluation) replace the draw."""
    kind: str = "plane"                      # "plane" (flat / ramps) | "noisy" (height field NP0/NP1)
    ramp_range_deg: Optional[tuple] = None   # ramp ~ U(range) per episode; default (-5, 5) plane, (0, 0) noisy
    rough_fraction: float = 0.0              # fraction of episodes on rough training ground (kind "noisy")
    rough_amplitude_range_m: tuple = (0.0, 0.09)   # their amplitude ~ U(range) (the noisy grid's 0-9 cm)
    noisy_realisation: str = "NP0"           # default noisy plane at reset (kind "noisy"), overridable per env
    noisy_resolution_m: float = 0.5
    noisy_amplitude_m: float = 0.05
    noisy_contact: str = "planes"            # noisy ground contact: "planes" (per-sphere tangent planes) | "hfield"


@dataclasses.dataclass(frozen=True)
class ResetConfig:
    """The state an episode starts in."""
    rsi: bool = True                         # Reference State Initialisation; False: phase 0 every episode
    rsi_window_s: Optional[float] = None     # 0: whole cycle; > 0: start time ~ U(0, window) (preset)
    rsi_root_velocity: str = "zero"          # torso velocity at reset: "zero" (authors) | "command" (v_cmd forward)
    spawn_clearance_m: float = 0.02          # lowest foot point above the ground at reset


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """The reward terms (the paper's equations; see the module docstring for the preset differences) and the
    termination rule, whose reward enters the alive term."""
    imitation_decay_alpha: float = 0.0       # w_imitation = 1 - alpha p, w_gait = 1 + alpha p; alpha in [0, 1)
    imitation_reward: bool = True            # False: the PPO baseline (imitation terms logged, not rewarded)
    imitation_pos_weights: tuple = (0.75, 0.75, 0.25)   # hip, knee, ankle
    imitation_vel_weights: Optional[tuple] = None       # hip, knee, ankle (preset)
    imitation_pos_exp_scale: float = 5.0
    imitation_vel_exp_scale: float = 0.2
    torso_pitch_weight: float = 0.0          # not in the paper: w_torso exp(-k |pitch|), the trunk kept upright
    torso_pitch_exp_scale: float = 5.0       # 1/rad
    speed_weight: float = 0.6
    speed_exp_scale: Optional[float] = None
    torque_scale: float = 1e-3
    torque_reduction: Optional[str] = None   # "sum" | "mean" over the actuated joints (preset)
    contact_weight: Optional[float] = None   # multiplies the contact term (preset)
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


@dataclasses.dataclass(frozen=True)
class SolverConfig:
    """MJX's constraint-solver loops (``mjx_biped.mjx_solver``); the defaults are MJX's own."""
    loop: str = "while"                      # solver iterations: "while" (MJX's) | "fixed" (mjx_solver)
    cholesky: str = "xla"                    # Cholesky solves: "xla" (MJX's) | "unrolled" (mjx_solver)
    linesearch: str = "scan"                 # line-search loop: "scan" (MJX's) | "while" (mjx_solver)


# The flat layout's field names (before the groups) -> their paths now.
_FLAT_LAYOUT = {
    **{f"{name}": f"command.{new}" for name, new in
       (("speed_range_mps", "speed_range_mps"), ("command_knots", "knots"), ("command_knot_dt_s", "knot_dt_s"))},
    "terrain": "terrain.kind",
    **{name: f"terrain.{name}" for name in ("ramp_range_deg", "noisy_realisation", "noisy_resolution_m",
                                            "noisy_amplitude_m", "noisy_contact")},
    **{name: f"reset.{name}" for name in ("rsi", "rsi_window_s", "rsi_root_velocity", "spawn_clearance_m")},
    **{f.name: f"reward.{f.name}" for f in dataclasses.fields(RewardConfig)},
    "solver_loop": "solver.loop", "cholesky": "solver.cholesky", "linesearch": "solver.linesearch",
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
    leg_lengths_m: tuple = (model_lib.LEG_LENGTH_M, model_lib.LEG_LENGTH_M)  # generator input (right, left)
    reference_in_observation: bool = True    # False: reference components of the observation are zeros
    # episodes
    episode_length_s: float = 3.0            # authors' training length; truncation after this
    reward_preset: str = "paper"
    command: CommandConfig = dataclasses.field(default_factory=CommandConfig)
    terrain: TerrainConfig = dataclasses.field(default_factory=TerrainConfig)
    reset: ResetConfig = dataclasses.field(default_factory=ResetConfig)
    reward: RewardConfig = dataclasses.field(default_factory=RewardConfig)
    solver: SolverConfig = dataclasses.field(default_factory=SolverConfig)

    ALIASES = _FLAT_LAYOUT   # not a field (no annotation): read by config_tree.canonical

    @classmethod
    def build(cls, overrides: dict | None = None) -> "EnvConfig":
        """The defaults with ``overrides`` (``{path: value}``, group dicts or the flat layout's names)."""
        return config_tree.build(cls, overrides)

    def replace(self, overrides: dict | None = None) -> "EnvConfig":
        """This config with ``overrides`` replaced (fields derived at construction keep their values)."""
        return config_tree.replace(self, overrides)

    def __post_init__(self):
        for name, cls in (("command", CommandConfig), ("terrain", TerrainConfig), ("reset", ResetConfig),
                          ("reward", RewardConfig), ("solver", SolverConfig)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"EnvConfig.{name}={getattr(self, name)!r}: expected a {cls.__name__} (build "
                                 f"configs from paths with EnvConfig.build)")
        if self.reward_preset not in REWARD_PRESETS:
            raise ValueError(f"reward_preset={self.reward_preset!r} is not one of {REWARD_PRESETS}")
        fill = {p: v for p, v in _PRESET_VALUES[self.reward_preset].items() if config_tree.get(self, p) is None}
        if self.terrain.ramp_range_deg is None:
            fill["terrain.ramp_range_deg"] = ((0.0, 0.0) if self.terrain.kind == "noisy" and not
                                              self.terrain.rough_fraction > 0 else (-5.0, 5.0))
        for path in ("max_torque_nm", "command.speed_range_mps", "terrain.ramp_range_deg", "leg_lengths_m",
                     "terrain.rough_amplitude_range_m",
                     "reward.imitation_pos_weights", "reward.imitation_vel_weights", "reward.alive_band_m",
                     "reward.terminate_height_range_m"):
            value = fill.get(path, config_tree.get(self, path))
            fill[path] = tuple(float(x) for x in np.asarray(value, float).ravel())
        filled = config_tree.with_values(self, fill)
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, getattr(filled, f.name))
        self._validate()

    def _validate(self):
        def fail(name, got, expected):
            raise ValueError(f"EnvConfig.{name}={got!r}: expected {expected}")

        c, t, r, w, s = self.command, self.terrain, self.reset, self.reward, self.solver
        if self.torso_actuation not in model_lib.TORSO_ACTUATIONS:
            fail("torso_actuation", self.torso_actuation, f"one of {model_lib.TORSO_ACTUATIONS}")
        if t.kind not in terrain_lib.TERRAIN_KINDS:
            fail("terrain.kind", t.kind, f"one of {terrain_lib.TERRAIN_KINDS}")
        if len(self.max_torque_nm) != 7:
            fail("max_torque_nm", self.max_torque_nm, "7 values (torso, right hip, knee, ankle, left hip, knee, ankle)")
        if any(not (x > 0 and np.isfinite(x)) for x in self.max_torque_nm):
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
        for path in ("command.speed_range_mps", "terrain.ramp_range_deg", "terrain.rough_amplitude_range_m",
                     "reward.alive_band_m", "reward.terminate_height_range_m"):
            v = config_tree.get(self, path)
            if len(v) != 2 or not v[0] <= v[1]:
                fail(path, v, "a pair (low, high) with low <= high")
        if c.speed_range_mps[0] < 0 or c.speed_range_mps[1] > 3.0:
            fail("command.speed_range_mps", c.speed_range_mps,
                 "speeds within [0, 3] m/s (the generator's input range)")
        if any(abs(a) > terrain_lib.MAX_RAMP_DEG for a in t.ramp_range_deg):
            fail("terrain.ramp_range_deg", t.ramp_range_deg,
                 f"angles within [-{terrain_lib.MAX_RAMP_DEG}, {terrain_lib.MAX_RAMP_DEG}] deg")
        if not 0.0 <= t.rough_fraction <= 1.0:
            fail("terrain.rough_fraction", t.rough_fraction, "a fraction in [0, 1]")
        if t.rough_fraction > 0 and (t.kind != "noisy" or t.noisy_contact != "planes"):
            fail("terrain.rough_fraction", t.rough_fraction,
                 f"0 unless terrain.kind='noisy' with noisy_contact='planes' (got kind {t.kind!r}, contact "
                 f"{t.noisy_contact!r}): rough and plane episodes share the per-sphere planes")
        if t.kind == "noisy" and t.ramp_range_deg != (0.0, 0.0) and not t.rough_fraction > 0:
            fail("terrain.ramp_range_deg", t.ramp_range_deg,
                 "(0, 0) with terrain kind 'noisy' (noisy planes are not tilted; ramps there are for the plane "
                 "episodes of rough-ground training, terrain.rough_fraction > 0)")
        if t.noisy_realisation not in terrain_lib.ALL_REALISATIONS:
            fail("terrain.noisy_realisation", t.noisy_realisation, f"one of {sorted(terrain_lib.ALL_REALISATIONS)}")
        if t.noisy_resolution_m not in terrain_lib.RESOLUTIONS_M:
            fail("terrain.noisy_resolution_m", t.noisy_resolution_m, f"one of {terrain_lib.RESOLUTIONS_M}")
        if t.noisy_contact not in terrain_lib.NOISY_CONTACTS:
            fail("terrain.noisy_contact", t.noisy_contact,
                 f"one of {terrain_lib.NOISY_CONTACTS} (see mjx_biped.terrain)")
        lo, hi = terrain_lib.AMPLITUDE_RANGE_M
        if not lo <= t.noisy_amplitude_m <= hi:
            fail("terrain.noisy_amplitude_m", t.noisy_amplitude_m, f"an amplitude in [{lo}, {hi}] m")
        if not (lo <= t.rough_amplitude_range_m[0] and t.rough_amplitude_range_m[1] <= hi):
            fail("terrain.rough_amplitude_range_m", t.rough_amplitude_range_m, f"amplitudes within [{lo}, {hi}] m")
        if s.loop not in mjx_solver.LOOPS:
            fail("solver.loop", s.loop, f"one of {mjx_solver.LOOPS} (see mjx_biped.mjx_solver)")
        if s.cholesky not in mjx_solver.CHOLESKY:
            fail("solver.cholesky", s.cholesky, f"one of {mjx_solver.CHOLESKY} (see mjx_biped.mjx_solver)")
        if s.linesearch not in mjx_solver.LINESEARCH:
            fail("solver.linesearch", s.linesearch, f"one of {mjx_solver.LINESEARCH} (see mjx_biped.mjx_solver)")
        if r.rsi_window_s < 0:
            fail("reset.rsi_window_s", r.rsi_window_s, "0 (whole cycle) or a window > 0 s")
        if r.rsi_root_velocity not in ("zero", "command"):
            fail("reset.rsi_root_velocity", r.rsi_root_velocity, "'zero' or 'command'")
        if not r.spawn_clearance_m >= 0:
            fail("reset.spawn_clearance_m", r.spawn_clearance_m, ">= 0 m")
        if len(self.leg_lengths_m) != 2 or any(not x > 0 for x in self.leg_lengths_m):
            fail("leg_lengths_m", self.leg_lengths_m, "two lengths > 0 m (right, left)")
        if int(c.knots) != c.knots or c.knots < 1:
            fail("command.knots", c.knots, "an integer >= 1")
        if not c.knot_dt_s > 0:
            fail("command.knot_dt_s", c.knot_dt_s, "> 0 s")
        for path in ("reward.imitation_reward", "reference_in_observation", "reset.rsi"):
            if not isinstance(config_tree.get(self, path), (bool, np.bool_)):
                fail(path, config_tree.get(self, path), "True or False")
        if not 0.0 <= w.imitation_decay_alpha < 1.0:
            fail("reward.imitation_decay_alpha", w.imitation_decay_alpha, "a value in [0, 1)")
        for name in ("imitation_pos_weights", "imitation_vel_weights"):
            v = getattr(w, name)
            if len(v) != 3 or any(x < 0 for x in v):
                fail(f"reward.{name}", v, "3 weights >= 0 (hip, knee, ankle)")
        for name in ("contact_weight", "torso_pitch_weight"):
            if not getattr(w, name) >= 0:
                fail(f"reward.{name}", getattr(w, name), ">= 0")
        if w.torque_reduction not in TORQUE_REDUCTIONS:
            fail("reward.torque_reduction", w.torque_reduction, f"one of {TORQUE_REDUCTIONS}")
        if w.termination_reward_mode not in TERMINATION_REWARD_MODES:
            fail("reward.termination_reward_mode", w.termination_reward_mode, f"one of {TERMINATION_REWARD_MODES}")
        for name in ("imitation_pos_exp_scale", "imitation_vel_exp_scale", "torso_pitch_exp_scale", "speed_exp_scale",
                     "torque_scale", "contact_force_threshold_n", "terminate_pitch_rad"):
            if not getattr(w, name) > 0:
                fail(f"reward.{name}", getattr(w, name), "> 0")

    @property
    def n_substeps(self) -> int:
        return int(round(self.ctrl_dt_s / self.sim_dt_s))

    @property
    def episode_steps(self) -> int:
        return int(round(self.episode_length_s / self.ctrl_dt_s))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


# Paths of the fields that may differ between the members of one training program (a population,
# mjx_biped.ppo.population): the environment reads them only in jnp arithmetic and selects (booleans as
# jnp.where), never in Python control flow, shapes or in ``BipedEnv.__init__``, so a member's value can be a traced
# array. Everything else is static configuration: members that differ in it are different programs.
MEMBER_DATA_FIELDS = (
    "reward.imitation_decay_alpha", "reward.imitation_reward", "reference_in_observation", "reset.rsi",
    "reset.rsi_window_s", "reward.imitation_pos_weights", "reward.imitation_vel_weights",
    "reward.imitation_pos_exp_scale", "reward.imitation_vel_exp_scale", "reward.torso_pitch_weight",
    "reward.torso_pitch_exp_scale", "reward.speed_weight", "reward.speed_exp_scale", "reward.torque_scale",
    "reward.alive_reward", "reward.alive_band_penalty",
    "reward.alive_band_m", "reward.terminate_pitch_rad", "reward.terminate_height_range_m",
    "reward.termination_reward", "reward.contact_weight", "reward.contact_force_threshold_n",
    "reward.swing_clearance_m",
    "terrain.rough_fraction", "terrain.rough_amplitude_range_m",
    "reward.double_support_gain", "reward.swing_clearance_gain", "reward.stance_count_gain",
)


def env_with_member_values(env, values: dict, data_fields):
    """A shallow copy of ``env`` whose ``config`` holds ``values`` (paths of ``data_fields`` only; see
    ``config_tree.with_values``): one population member's numbers inside a program shared by members."""
    bad = sorted(set(values) - set(data_fields))
    if bad:
        raise ValueError(f"fields {bad} are not member data (member-data fields: {tuple(data_fields)})")
    new = copy.copy(env)
    new.config = config_tree.with_values(env.config, values)
    return new
