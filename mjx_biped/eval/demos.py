"""The paper's four demos (and the joint-trajectory and video walks) as grids of trials.

A demo is a grid of named axes, the trials axis last; its N = prod(shape) trials run as one batched rollout
(``mjx_biped.eval.rollout``), trial i being grid cell ``np.unravel_index(i, shape)``. Each demo says which
environment it needs (``terrain``: "plane" for flat ground and ramps, "noisy" for the height-field planes),
its per-trial reset parameters and duration, and how its traces become results (through
``mjx_biped.eval.metrics``, the one place where the metrics are defined).

Grids (``full`` = the Table-1 evaluation; ``quick`` = a CPU smoke grid of the same shape of computation):

  velocity  commanded speed 0.1..2.1 m/s (41, authors' grid; paper: 0-2.2) x 5 trials, flat, 5 s
            (1 s warm-up + 4 s measured; authors: 4 s from t = 0).
  rotation  ramp -15..+15 deg (31) x speed 0.2..2.0 m/s (10, authors' grid) x 3 trials, 5 s.
  noisy     plane NP0/NP1 x resolution gamma {0.25, 0.5, 1, 2} m x amplitude 1..20 cm (20, paper; authors
            1..19) x speed 0.2..2.0 m/s (10, authors) x 3 trials, until 10 m or 20 s.
  tracking  one episode (x trials, 1 by default): command 0.4 m/s for 2 s, up to 2.0 m/s at 0.2 m/s^2, 2 s at
            2.0, back down to 0.4 m/s (20 s, knots every 1 s, linear in between).
  joints    flat, 0.6 / 1.2 / 1.8 m/s x 5 trials, 8 s: joint angles against the reference's gait phase after a
            2 s warm-up, and the imitation metrics (``mjx_biped.eval.imitation``).
  videos    one walk per terrain kind at 1.0 m/s (flat, ramp +5 deg, NP0 gamma 0.5 m amplitude 5 cm), 10 s.
  walk      the shipped policy's acceptance test (not a paper demo): flat, commanded 0.4..1.6 m/s (13) x 8 trials,
            until 10 m or 40 s. Passes when >= 90 % of trials reach 10 m without falling and the mean over those
            trials of |v - v*| is <= 0.15 m/s (v: mean speed from the 1 s warm-up to the 10 m mark), and, for
            configurations trained with the full imitation reward, the joints demo meets the imitation
            criterion at 1.2 m/s (``walk_verdict``; asking for the walk test runs the joints demo too).

Trials differ only by their reset: the environment draws the reference start phase per trial from the
policy's training config (RSI: uniform over the configured window; without RSI every trial starts at phase 0
and the trials of a cell are identical, the policy and physics being deterministic).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import numpy as np

from mjx_biped import terrain as terrain_lib
from mjx_biped.env import rewards
from mjx_biped.eval import imitation
from mjx_biped.eval import metrics as M

TERRAINS = ("plane", "noisy")

# Tracking profile (knots every TRACKING_KNOT_DT_S seconds). The plane environment of an evaluation uses these
# knots for every demo (constant commands are constant knot vectors), so one compiled rollout serves all.
TRACKING_KNOT_DT_S = 1.0


def tracking_profile(low=0.4, high=2.0, hold_s=2, ramp_s=8) -> np.ndarray:
    up = np.linspace(low, high, ramp_s + 1)
    return np.concatenate([np.full(hold_s, low), up, np.full(hold_s - 1, high), up[::-1]]).astype(np.float64)


@dataclasses.dataclass(frozen=True)
class Demo:
    """One demo grid. ``axes``: ((name, values), ...) with "trial" last; ``duration_s``: episode length;
    ``summarise(demo, traces, dt_s)`` -> results dict."""
    name: str
    terrain: str
    axes: tuple
    duration_s: float
    description: str
    warmup_s: float = 0.0
    keep: tuple = ()                      # extra traces to keep on the host ("qpos", "phase")
    stop_on_goal: bool = False            # early stop once every trial fell or reached the goal
    profile_mps: tuple | None = None      # tracking: knot values

    def __post_init__(self):
        if self.terrain not in TERRAINS:
            raise ValueError(f"demo {self.name!r}: terrain {self.terrain!r} is not one of {TERRAINS}")
        names = [a[0] for a in self.axes]
        if not names or names[-1] != "trial" or len(set(names)) != len(names):
            raise ValueError(f"demo {self.name!r}: axes {names} must be unique with 'trial' last")
        for name, values in self.axes:
            if len(values) < 1:
                raise ValueError(f"demo {self.name!r}: axis {name!r} is empty")
        if not self.duration_s > 0 or not 0 <= self.warmup_s < self.duration_s:
            raise ValueError(f"demo {self.name!r}: need duration_s > warmup_s >= 0, got {self.duration_s}, "
                             f"{self.warmup_s}")
        if "ramp_deg" in names:
            terrain_lib.check_ramp_deg(self.axis("ramp_deg"), f"demo {self.name!r} ramp")

    # ---------------------------------------------------------------- grid
    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for _, v in self.axes)

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))

    @property
    def axis_names(self) -> tuple[str, ...]:
        return tuple(a[0] for a in self.axes)

    def axis(self, name):
        for n, v in self.axes:
            if n == name:
                return np.asarray(v)
        raise KeyError(f"demo {self.name!r} has no axis {name!r} (axes: {self.axis_names})")

    def cell_values(self) -> dict[str, np.ndarray]:
        """Every axis's value for each of the N trials (C order, trial fastest). ``{name: [N]}``."""
        idx = np.unravel_index(np.arange(self.size), self.shape)
        return {name: np.asarray(values)[i] for (name, values), i in zip(self.axes, idx)}

    def n_steps(self, dt_s: float) -> int:
        return int(round(self.duration_s / dt_s))

    # ---------------------------------------------------------------- resets
    def reset_params(self, n_knots: int) -> dict[str, np.ndarray]:
        """Per-trial reset arguments of ``BipedEnv.reset``: ``speed_profile_mps [N, K]``, ``ramp_rad [N]``,
        ``terrain_id [N]``, ``terrain_amplitude_m [N]``."""
        c = self.cell_values()
        N = self.size
        if self.profile_mps is not None:
            prof = np.asarray(self.profile_mps, float)
            if prof.size != n_knots:
                raise ValueError(f"demo {self.name!r}: profile has {prof.size} knots, the environment {n_knots}")
            speed = np.broadcast_to(prof, (N, n_knots))
        else:
            speed = np.repeat(np.asarray(c["speed_mps"], float)[:, None], n_knots, axis=1)
        ramp = np.deg2rad(c["ramp_deg"]) if "ramp_deg" in c else np.zeros(N)
        if "plane" in c:
            tid = np.array([terrain_lib.terrain_id(p, float(g)) for p, g in zip(c["plane"], c["resolution_m"])])
            amp = np.asarray(c["amplitude_m"], float)
        else:
            tid, amp = np.zeros(N, int), np.zeros(N)
        return {"speed_profile_mps": speed.astype(np.float32), "ramp_rad": ramp.astype(np.float32),
                "terrain_id": tid.astype(np.int32), "terrain_amplitude_m": amp.astype(np.float32)}

    def cells_index(self) -> tuple[np.ndarray, int]:
        """(cell index of every trial ``[N]``, number of cells): the grid without its trials axis."""
        n_trials = self.shape[-1]
        return np.arange(self.size) // n_trials, self.size // n_trials

    # ---------------------------------------------------------------- results
    def summarise(self, traces: dict, dt_s: float, env=None) -> dict:
        """Results of the demo's traces; ``env`` (the ``BipedEnv`` the traces came from) is needed by the
        joints demo only."""
        return SUMMARISERS[self.name](self, traces, dt_s, env)


# -------------------------------------------------------------------------------------------- summaries
def _velocity(demo: Demo, tr, dt, env=None):
    n, w = demo.n_steps(dt), int(round(demo.warmup_s / dt))
    v = M.mean_speed(tr["x_m"], dt, w, n)
    ok = M.survived(tr["terminated"], n)
    cell, n_cells = demo.cells_index()
    mean, sd, count = M.group_mean(v, ok, cell, n_cells)
    cmd = demo.axis("speed_mps")
    mse, n_all_fell = M.velocity_mse(mean, cmd)
    return {"scalars": {"velocity_mse": mse, "n_cells_all_fell": n_all_fell, "survival": float(ok.mean()),
                        "within_band_fraction": float(M.within_band(mean, cmd).mean())},
            "arrays": {"speed_cmd_mps": cmd, "speed_realised_mps": mean, "speed_sd_mps": sd,
                       "n_survived": count, "trial_speed_mps": v.reshape(demo.shape),
                       "trial_survived": ok.reshape(demo.shape)}}


def _rotation(demo: Demo, tr, dt, env=None):
    n = demo.n_steps(dt)
    s = M.rotation_success(tr["x_m"], tr["terminated"], n)
    cell, n_cells = demo.cells_index()
    rule = M.cell_rule_success(s, cell, n_cells)
    grid = s.reshape(demo.shape)
    return {"scalars": {"success_rotation": float(s.mean()), "success_cell_rule": float(rule.mean())},
            "arrays": {"ramp_deg": demo.axis("ramp_deg"), "speed_mps": demo.axis("speed_mps"),
                       "trial_success": grid, "success_vs_angle": grid.mean(axis=(1, 2)),
                       "success_vs_angle_speed": grid.mean(axis=2)}}


def _noisy(demo: Demo, tr, dt, env=None):
    n = demo.n_steps(dt)
    x, term = tr["x_m"], tr["terminated"]
    s = M.goal_success(x, term, n, M.GOAL_M).reshape(demo.shape)
    fell = M.fell_before_goal(x, term, n, M.GOAL_M).reshape(demo.shape)   # failures that are falls, not timeouts
    # which termination rule ended each fall (rewards.TERMINATION_CAUSES; 0 where the trial did not fall)
    cause = np.where(fell, M.fall_cause(term, tr["termination_cause"]).reshape(demo.shape), 0)
    r = M.max_range(x, term, n, M.RANGE_CAP_M).reshape(demo.shape)
    cell_range = r.max(axis=-1)                                            # [plane, gamma, amp, speed]
    planes = list(demo.axis("plane"))
    speed = np.asarray(demo.axis("speed_mps"))
    # not in the paper: the goal is 10 m in 20 s, so a policy that walks at its command cannot succeed below
    # 0.5 m/s, and only one that walks faster than commanded scores there; success over the commands that reach
    # the goal in time separates rough-ground robustness from overshooting slow commands
    reachable = speed * demo.duration_s >= M.GOAL_M
    scalars, arrays = {}, {"trial_success": s, "trial_fell": fell, "trial_fall_cause": cause,
                           "fall_cause_names": np.asarray(rewards.TERMINATION_CAUSES), "trial_range_m": r,
                           "cell_range_m": cell_range, "amplitude_m": demo.axis("amplitude_m"),
                           "resolution_m": demo.axis("resolution_m"), "speed_mps": speed}
    for i, p in enumerate(planes):
        scalars[f"success_{p}"] = float(s[i].mean())
        scalars[f"success_{p}_cmd_reaches_goal"] = (float(s[i][:, :, reachable].mean())
                                                      if reachable.any() else float("nan"))
        arrays[f"success_vs_speed_{p}"] = s[i].mean(axis=(0, 1, 3))
        arrays[f"fell_vs_speed_{p}"] = fell[i].mean(axis=(0, 1, 3))
        scalars[f"fell_{p}"] = float(fell[i].mean())
        arrays[f"fall_cause_counts_{p}"] = np.bincount(cause[i][fell[i]], minlength=len(rewards.TERMINATION_CAUSES))
        scalars[f"range_{p}"] = float(cell_range[i].mean())
        arrays[f"range_vs_amplitude_{p}"] = cell_range[i].mean(axis=(0, 2))
        arrays[f"range_vs_amplitude_resolution_{p}"] = cell_range[i].mean(axis=2)
        arrays[f"success_vs_amplitude_{p}"] = s[i].mean(axis=(0, 2, 3))
    arrays["planes"] = np.asarray(planes)
    return {"scalars": scalars, "arrays": arrays}


def _tracking(demo: Demo, tr, dt, env=None):
    w = int(round(demo.warmup_s / dt))
    win = int(round(M.TRACKING_WINDOW_S / dt))
    e = M.tracking_errors(tr["x_m"], tr["terminated"], tr["speed_cmd_mps"], dt, win, w)
    v = M.smoothed_speed(tr["x_m"], dt, win)
    nanmean = lambda a: float(np.mean(a[np.isfinite(a)])) if np.isfinite(a).any() else float("nan")
    return {"scalars": {"tracking_rmse_mps": nanmean(e["rmse_mps"]),
                        "tracking_mean_error_mps": nanmean(e["mean_error_mps"]),
                        "tracking_fell_fraction": float(np.mean(e["fell"]))},
            "arrays": {"time_s": np.arange(tr["x_m"].shape[1]) * dt, "speed_cmd_mps": tr["speed_cmd_mps"],
                       "speed_actual_mps": v, "fall_step": M.fall_step(tr["terminated"])}}


def _joints(demo: Demo, tr, dt, env=None):
    """Joint angles binned by reference phase, and the imitation metrics per commanded speed
    (``mjx_biped.eval.imitation``); ``env`` gives the reference the policy was trained to follow."""
    if env is None:
        raise ValueError("the joints demo needs its environment (the generator's reference) to be summarised")
    return imitation.summarise(tr["qpos"][:, :, 2:9], tr["phase"], tr["terminated"],
                               demo.cell_values()["speed_mps"], int(round(demo.warmup_s / dt)),
                               env.reference_angles)


WALK_GOAL_M = M.GOAL_M             # acceptance test: 10 m ...
WALK_MIN_SUCCESS = 0.90          # ... in >= 90 % of trials ...
WALK_MAX_SPEED_ERROR_MPS = 0.15  # ... with mean |v - v*| <= 0.15 m/s


def _walk(demo: Demo, tr, dt, env=None):
    n, w = demo.n_steps(dt), int(round(demo.warmup_s / dt))
    x, term = tr["x_m"], tr["terminated"]
    ok = M.goal_success(x, term, n, WALK_GOAL_M)
    g = np.minimum(M.goal_step(x, WALK_GOAL_M), n)
    idx = np.arange(x.shape[0])
    with np.errstate(invalid="ignore", divide="ignore"):
        v = np.where(ok & (g > w), (x[idx, g] - x[idx, w]) / ((g - w) * dt), np.nan)
    cmd = demo.cell_values()["speed_mps"]
    err = np.abs(v - cmd)
    mean_err = float(np.nanmean(err)) if ok.any() else float("nan")
    cell, n_cells = demo.cells_index()
    mean, _, count = M.group_mean(np.nan_to_num(v), ok, cell, n_cells)
    success = float(ok.mean())
    passed = bool(success >= WALK_MIN_SUCCESS and mean_err <= WALK_MAX_SPEED_ERROR_MPS)
    return {"scalars": {"walk_success": success, "walk_mean_abs_speed_error_mps": mean_err,
                        "walk_task_pass": passed, "walk_pass": passed, "walk_min_success": WALK_MIN_SUCCESS,
                        "walk_max_speed_error_mps": WALK_MAX_SPEED_ERROR_MPS},
            "arrays": {"speed_cmd_mps": demo.axis("speed_mps"), "speed_realised_mps": mean,
                       "success_vs_speed": ok.reshape(demo.shape).mean(axis=-1),
                       "trial_speed_mps": v.reshape(demo.shape), "trial_success": ok.reshape(demo.shape),
                       "n_reached": count}}


def walk_verdict(walk_scalars: dict, joints_scalars: dict | None, env_overrides: dict) -> dict:
    """The walk test's verdict: ``walk_task_pass`` (distance and speed, ``_walk``), the imitation criterion
    where it applies (``imitation.criterion_applies`` on the policy's training ``env_overrides``) and
    ``walk_pass`` = both. Without joints results the criterion, where it applies, fails."""
    task = bool(walk_scalars.get("walk_task_pass", walk_scalars["walk_pass"]))
    applies = imitation.criterion_applies(env_overrides)
    v = imitation.verdict(joints_scalars or {})
    out = {"walk_task_pass": task, "walk_imitation_applies": applies, "walk_imitation_pass": v["imitation_pass"],
           "walk_imitation_failed": ",".join(v["imitation_failed"]),
           **{f"walk_imitation_{k}": x for k, x in imitation.headline(joints_scalars or {}).items()}}
    out["walk_pass"] = bool(task and (v["imitation_pass"] or not applies))
    return out


def _videos(demo: Demo, tr, dt, env=None):
    return {"scalars": {}, "arrays": {"qpos": tr["qpos"], "fall_step": M.fall_step(tr["terminated"])}}


SUMMARISERS: dict[str, Callable] = {"velocity": _velocity, "rotation": _rotation, "noisy": _noisy,
                                    "tracking": _tracking, "joints": _joints, "videos_plane": _videos,
                                    "videos_noisy": _videos, "walk": _walk}

DEMOS = ("velocity", "rotation", "noisy", "tracking", "joints", "videos", "walk")
TABLE_DEMOS = ("velocity", "rotation", "noisy")


# -------------------------------------------------------------------------------------------- grids
def _trials(n):
    return ("trial", np.arange(int(n)))


def make_demos(names=DEMOS, quick: bool = False, trials: int | None = None) -> list[Demo]:
    """The demo grids by name ("videos" gives two: one on the plane env, one on the noisy env)."""
    bad = sorted(set(names) - set(DEMOS))
    if bad:
        raise ValueError(f"unknown demo(s) {bad}; known: {', '.join(DEMOS)}")
    if trials is not None and (int(trials) != trials or trials < 1):
        raise ValueError(f"trials={trials} must be an integer >= 1")
    names = tuple(names)
    if "walk" in names and "joints" not in names:       # the walk test's imitation criterion
        names += ("joints",)
    out = []
    tr = lambda default: _trials(trials if trials is not None else default)
    for name in names:
        if name == "velocity":
            speeds = np.linspace(0.1, 2.1, 5 if quick else 41)
            out.append(Demo("velocity", "plane", (("speed_mps", speeds), tr(1 if quick else 5)),
                            duration_s=3.0 if quick else 5.0, warmup_s=1.0 if quick else M.VELOCITY_WARMUP_S,
                            description="flat ground, commanded vs realised speed"))
        elif name == "rotation":
            angles = np.array([-15.0, 0.0, 15.0]) if quick else np.linspace(-15, 15, 31)
            speeds = np.array([0.6, 1.4]) if quick else np.linspace(0.2, 2.0, 10)
            out.append(Demo("rotation", "plane", (("ramp_deg", angles), ("speed_mps", speeds),
                                                  tr(1 if quick else 3)),
                            duration_s=3.0 if quick else 5.0, description="ramps, survival and forward progress"))
        elif name == "noisy":
            planes = np.array(list(terrain_lib.REALISATIONS))
            res = np.array([0.5]) if quick else np.array(terrain_lib.RESOLUTIONS_M)
            amps = np.array([0.02, 0.10]) if quick else np.arange(1, 21) / 100.0
            speeds = np.array([1.2]) if quick else np.linspace(0.2, 2.0, 10)
            out.append(Demo("noisy", "noisy", (("plane", planes), ("resolution_m", res), ("amplitude_m", amps),
                                               ("speed_mps", speeds), tr(1 if quick else 3)),
                            duration_s=M.TIME_LIMIT_S, stop_on_goal=True, keep=("termination_cause",),
                            description="noisy planes NP0/NP1: reach 10 m within 20 s"))
        elif name == "tracking":
            prof = tracking_profile()
            out.append(Demo("tracking", "plane", (tr(1),), duration_s=TRACKING_KNOT_DT_S * (prof.size - 1),
                            warmup_s=2.0, profile_mps=tuple(prof.tolist()),
                            description="one episode, command ramps 0.4 -> 2.0 -> 0.4 m/s"))
        elif name == "joints":
            out.append(Demo("joints", "plane", (("speed_mps", np.array(imitation.SPEEDS_MPS)),
                                                tr(1 if quick else 5)),
                            duration_s=4.0 if quick else 8.0, warmup_s=2.0, keep=("qpos", "phase"),
                            description="joint angles vs the reference's gait phase at 0.6, 1.2, 1.8 m/s, flat"))
        elif name == "videos":
            d = 4.0 if quick else 10.0
            out.append(Demo("videos_plane", "plane", (("ramp_deg", np.array([0.0, 5.0])),
                                                      ("speed_mps", np.array([1.0])), _trials(1)),
                            duration_s=d, keep=("qpos",), description="walks for the videos: flat and ramp"))
            out.append(Demo("videos_noisy", "noisy", (("plane", np.array(["NP0"])), ("resolution_m", np.array([0.5])),
                                                      ("amplitude_m", np.array([0.05])),
                                                      ("speed_mps", np.array([1.0])), _trials(1)),
                            duration_s=d, keep=("qpos",), description="walk for the video: noisy plane"))
        elif name == "walk":
            speeds = np.array([0.4, 1.0, 1.6]) if quick else np.round(np.arange(0.4, 1.65, 0.1), 2)
            out.append(Demo("walk", "plane", (("speed_mps", speeds), tr(1 if quick else 8)),
                            duration_s=40.0, warmup_s=1.0, stop_on_goal=True,
                            description="acceptance test: flat, 0.4-1.6 m/s, reach 10 m without falling"))
    return out


def video_walks(demo: Demo) -> list[dict]:
    """Name and trial index of each walk of a videos demo, with the values needed to rebuild its terrain."""
    c = demo.cell_values()
    if demo.name == "videos_plane":
        return [{"name": "flat" if a == 0 else f"ramp_{a:+.0f}deg", "index": i, "ramp_deg": float(a),
                 "speed_mps": float(c["speed_mps"][i])} for i, a in enumerate(c["ramp_deg"])]
    return [{"name": f"noisy_{c['plane'][i]}_gamma{c['resolution_m'][i]:g}m_{100 * c['amplitude_m'][i]:.0f}cm",
             "index": i, "plane": str(c["plane"][i]), "resolution_m": float(c["resolution_m"][i]),
             "amplitude_m": float(c["amplitude_m"][i]), "speed_mps": float(c["speed_mps"][i])}
            for i in range(demo.size)]
