"""The one definition of every evaluation metric (used by all demos, the report and the tests).

Traces: every function takes per-trial traces recorded by ``mjx_biped.eval.rollout`` as numpy arrays of shape
``[N, T + 1]`` (N trials, T control steps): index 0 is the state right after the reset, index t the state
after control step t (control step dt = ``EnvConfig.ctrl_dt_s``, 10 ms).

* ``x_m``: the torso CoM's forward position (world frame, m). Distance travelled = ``x_m[:, t] - x_m[:, 0]``.
* ``terminated``: 1.0 where the environment's termination rule holds after step t (``env.rewards.terminated``:
  torso pitch or torso height above the terrain under the torso outside the configured limits, or a non-finite
  state); 0.0 at index 0.
* ``termination_cause``: which of those rules ended the step (``env.rewards.TERMINATION_CAUSES``: 1 pitch, 2
  torso too low, 3 too high, 4 non-finite; 0 while running).

Definitions (FACTS.md "Evaluation (authors' code)" where it gives one; our choices are marked):

* **Fall**: the first step t >= 1 with ``terminated``; ``fall_step`` = that t, or ``T + 1`` when the trial
  never falls. Everything after a fall is ignored by every metric.
* **Survival**: no fall within the first ``n_steps`` control steps.
* **Fall cause**: ``termination_cause`` at the fall step (``fall_cause``). A "high" termination on a noisy
  plane is a trough under the torso, not necessarily a fall; the noisy demo counts the causes of its falls.
* **Mean speed** of a trial (velocity comparison): the torso's forward displacement between the end of the
  warm-up and the end of the episode divided by that time, ``(x[n] - x[w]) / ((n - w) dt)``. The first
  ``warmup_s`` seconds (our choice: 1 s, about one stride) are excluded, so the start from the reference pose
  does not bias the speed. Only trials that survive the whole episode contribute (authors: fallen trials are
  dropped from the speed average).
* **Realised speed of a cell** (one commanded speed): the mean of its surviving trials' mean speeds; NaN if all
  of its trials fell.
* **Velocity difference MSE** (Table 1): the mean over cells of (realised - commanded)^2 over the cells with at
  least one surviving trial; the number of cells with none is reported beside it (``n_cells_all_fell``).
* **Rotation success** of a trial: it survives the episode and its net forward displacement is >= 0 (authors:
  walking backwards counts as a failure). The Table-1 value is the mean over all trials of all cells.
  (The authors' script instead calls a cell of 3 trials a success when at most one failed; that variant, as
  "at least 2/3 of a cell's trials succeed", is reported beside it as ``success_cell_rule``.)
* **Range** of a trial (noisy planes): the largest forward distance travelled at or before the fall (or the
  time limit), clipped to ``[0, cap]`` with cap = 10 m. The range of a cell is the maximum over its trials
  (authors' "max range"); the Table-1 value is the mean over cells.
* **Goal success** of a trial (noisy planes): the distance travelled reaches ``goal_m`` (10 m) at a step
  strictly before any fall and within the time limit (20 s). Timing out without falling is a failure. The
  Table-1 value is the mean over all trials.
* **Imitation** (joints demo, flat ground, constant command): joint angles are binned by the reference phase
  (``N_PHASE_BINS`` bins over the cycle, 0 = right foot strike of the reference) over the steps after the
  warm-up and before any fall; the *imitation RMSE* of a joint is the RMSE over the bins of the binned mean of
  (angle - target at that step's phase), the target being the generator's reference or the gait data (so each
  bin compares the mean angle with the mean target over the same steps: no bias from where the steps fall in
  a bin), in degrees; hip, knee and ankle values are the mean of the right and left legs' RMSEs. Because the bins follow the reference's phase, a
  gait that lags the reference by a fraction of a cycle shows as an error. The *step RMSE* compares every step's
  angle with the reference at that step's phase (the binned mean's error plus the cycle-to-cycle spread).
  *Torso pitch*: mean of |pitch|, the signed mean and the peak |pitch| over the same steps (deg; + = leaning
  back).
* **Tracking** (velocity tracking): the actual speed at step t is the centred moving average of the
  displacement over ``window_s`` (1 s, about one stride): ``(x[t + h] - x[t - h]) / (2 h dt)``; errors are
  taken over the steps after the warm-up, before any fall, where the window fits.
"""

from __future__ import annotations

import math

import numpy as np

RANGE_CAP_M = 10.0            # range is capped at the goal distance (authors: floor length 10 m)
GOAL_M = 10.0                 # noisy-plane success: pass 10 m ...
TIME_LIMIT_S = 20.0           # ... within 20 s
VELOCITY_WARMUP_S = 1.0       # our choice (the authors average from t = 0)
TRACKING_WINDOW_S = 1.0       # our choice: about one stride
SPEED_BAND = 0.10             # the +-10 % band of the velocity figure (paper)
CELL_RULE_FRACTION = 2.0 / 3.0  # authors' rotation cell rule: at most 1 of 3 trials may fail
N_PHASE_BINS = 50             # imitation: bins over the reference's gait cycle
LEG_JOINT_KINDS = ("hip", "knee", "ankle")   # the gait order's right leg is 0..2, the left 3..5


# ------------------------------------------------------------------------------------------ validation
def _traces(*arrays, names=None):
    out = []
    shape = None
    for i, a in enumerate(arrays):
        a = np.asarray(a, dtype=np.float64)
        name = names[i] if names else f"argument {i}"
        if a.ndim != 2 or a.shape[1] < 2:
            raise ValueError(f"{name} must be a trace of shape [N trials, T + 1 >= 2 steps], got {a.shape}")
        if shape is not None and a.shape != shape:
            raise ValueError(f"{name} has shape {a.shape}, expected {shape} like the other traces")
        shape = a.shape
        out.append(a)
    return out


def _steps(n_steps, T, what="n_steps"):
    n = int(n_steps)
    if n != n_steps or not 1 <= n <= T:
        raise ValueError(f"{what}={n_steps} must be an integer in [1, {T}] (the trace has {T} steps)")
    return n


# ------------------------------------------------------------------------------------------ falls
def fall_step(terminated) -> np.ndarray:
    """First control step (>= 1) at which the trial is terminated; ``T + 1`` if never. ``[N]`` int."""
    (term,) = _traces(terminated, names=["terminated"])
    T = term.shape[1] - 1
    hit = term[:, 1:] > 0.5
    first = np.argmax(hit, axis=1) + 1
    return np.where(hit.any(axis=1), first, T + 1).astype(np.int64)


def survived(terminated, n_steps) -> np.ndarray:
    """True where no fall happens within the first ``n_steps`` control steps. ``[N]`` bool."""
    T = np.shape(terminated)[1] - 1
    return fall_step(terminated) > _steps(n_steps, T)


def travelled(x_m) -> np.ndarray:
    """Forward distance from the start ``[N, T + 1]``."""
    (x,) = _traces(x_m, names=["x_m"])
    return x - x[:, :1]


# ------------------------------------------------------------------------------------------ speed
def mean_speed(x_m, dt_s, warmup_steps, n_steps) -> np.ndarray:
    """Per-trial mean speed after the warm-up: ``(x[n] - x[w]) / ((n - w) dt)``. ``[N]``."""
    (x,) = _traces(x_m, names=["x_m"])
    T = x.shape[1] - 1
    n = _steps(n_steps, T)
    w = int(warmup_steps)
    if not 0 <= w < n:
        raise ValueError(f"warmup_steps={warmup_steps} must be in [0, n_steps={n})")
    if not dt_s > 0:
        raise ValueError(f"dt_s={dt_s} must be > 0")
    return (x[:, n] - x[:, w]) / ((n - w) * dt_s)


def group_mean(values, valid, groups, n_groups) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, SD and count of ``values`` over the ``valid`` members of each group ``0..n_groups-1``.
    Groups without a valid member get NaN mean and SD. ``[n_groups]`` each."""
    values, valid, groups = np.asarray(values, float), np.asarray(valid, bool), np.asarray(groups, int)
    if not values.shape == valid.shape == groups.shape or values.ndim != 1:
        raise ValueError(f"values, valid and groups must be 1-D of equal length, got {values.shape}, "
                         f"{valid.shape}, {groups.shape}")
    if groups.size and (groups.min() < 0 or groups.max() >= n_groups):
        raise ValueError(f"group indices must lie in [0, {n_groups})")
    count = np.bincount(groups[valid], minlength=n_groups).astype(float)
    s1 = np.bincount(groups[valid], weights=values[valid], minlength=n_groups)
    s2 = np.bincount(groups[valid], weights=values[valid] ** 2, minlength=n_groups)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 0, s1 / np.maximum(count, 1), np.nan)
        var = np.where(count > 0, s2 / np.maximum(count, 1) - mean ** 2, np.nan)
    return mean, np.sqrt(np.maximum(var, 0.0)), count


def velocity_mse(realised_mps, commanded_mps) -> tuple[float, int]:
    """(MSE over the cells with a realised speed, number of cells without one (all trials fell))."""
    r, c = np.asarray(realised_mps, float), np.asarray(commanded_mps, float)
    if r.shape != c.shape:
        raise ValueError(f"realised {r.shape} and commanded {c.shape} speeds differ in shape")
    ok = np.isfinite(r)
    mse = float(np.mean((r[ok] - c[ok]) ** 2)) if ok.any() else float("nan")
    return mse, int((~ok).sum())


def within_band(realised_mps, commanded_mps, band=SPEED_BAND) -> np.ndarray:
    """True where |realised - commanded| <= band * commanded (the figure's +-10 % band)."""
    r, c = np.asarray(realised_mps, float), np.asarray(commanded_mps, float)
    return np.isfinite(r) & (np.abs(r - c) <= band * np.abs(c))


# ------------------------------------------------------------------------------------------ success
def rotation_success(x_m, terminated, n_steps) -> np.ndarray:
    """Survives ``n_steps`` and the net displacement over them is >= 0. ``[N]`` bool."""
    x, _ = _traces(x_m, terminated, names=["x_m", "terminated"])
    n = _steps(n_steps, x.shape[1] - 1)
    return survived(terminated, n) & (x[:, n] - x[:, 0] >= 0.0)


def cell_rule_success(trial_success, groups, n_groups, min_fraction=CELL_RULE_FRACTION) -> np.ndarray:
    """The authors' rotation-cell rule, generalised: a cell succeeds when at least ``min_fraction`` of its trials
    succeed (authors: at most 1 failure of 3 trials, i.e. 2/3)."""
    s = np.asarray(trial_success, bool)
    g = np.asarray(groups, int)
    good = np.bincount(g, weights=s.astype(float), minlength=n_groups)
    total = np.bincount(g, minlength=n_groups)
    return (total > 0) & (good >= min_fraction * total - 1e-9)


def max_range(x_m, terminated, n_steps, cap_m=RANGE_CAP_M) -> np.ndarray:
    """Largest distance travelled at or before the fall and within ``n_steps``, clipped to [0, cap]. ``[N]``."""
    d = travelled(x_m)
    (term,) = _traces(terminated, names=["terminated"])
    if term.shape != d.shape:
        raise ValueError(f"terminated {term.shape} and x_m {d.shape} differ in shape")
    T = d.shape[1] - 1
    n = _steps(n_steps, T)
    last = np.minimum(fall_step(term), n)                                    # last counted step
    t = np.arange(T + 1)[None, :]
    masked = np.where(t <= last[:, None], d, -np.inf)
    return np.clip(masked.max(axis=1), 0.0, cap_m)


def goal_step(x_m, goal_m=GOAL_M) -> np.ndarray:
    """First step at which the distance travelled reaches ``goal_m``; ``T + 1`` if never. ``[N]`` int."""
    d = travelled(x_m)
    T = d.shape[1] - 1
    hit = d >= goal_m
    return np.where(hit.any(axis=1), np.argmax(hit, axis=1), T + 1).astype(np.int64)


def goal_success(x_m, terminated, n_steps, goal_m=GOAL_M) -> np.ndarray:
    """Reaches ``goal_m`` strictly before any fall and within ``n_steps`` (the time limit). ``[N]`` bool."""
    x, term = _traces(x_m, terminated, names=["x_m", "terminated"])
    n = _steps(n_steps, x.shape[1] - 1)
    g = goal_step(x, goal_m)
    return (g <= n) & (g < fall_step(term))


def fell_before_goal(x_m, terminated, n_steps, goal_m=GOAL_M) -> np.ndarray:
    """Fell within ``n_steps`` and not after reaching ``goal_m``: the failures of ``goal_success`` that are falls;
    its other failures ran out of time standing. ``[N]`` bool."""
    x, term = _traces(x_m, terminated, names=["x_m", "terminated"])
    n = _steps(n_steps, x.shape[1] - 1)
    f = fall_step(term)
    return (f <= n) & (f <= goal_step(x, goal_m))


def fall_cause(terminated, cause) -> np.ndarray:
    """The ``termination_cause`` code (``env.rewards.TERMINATION_CAUSES``) at each trial's fall step; 0 for a
    trial that never fell. ``[N]`` int."""
    term, c = _traces(terminated, cause, names=["terminated", "termination_cause"])
    f = fall_step(term)
    fell = f < term.shape[1]
    return np.where(fell, c[np.arange(len(f)), np.minimum(f, term.shape[1] - 1)], 0).astype(np.int64)


def done_for_goal(x_m, terminated, goal_m=GOAL_M) -> np.ndarray:
    """True where nothing later can change the goal metrics: fallen or goal reached (early-stop test)."""
    x, term = _traces(x_m, terminated, names=["x_m", "terminated"])
    T = x.shape[1] - 1
    return (fall_step(term) <= T) | (goal_step(x, goal_m) <= T)


# ------------------------------------------------------------------------------------------ tracking
def smoothed_speed(x_m, dt_s, window_steps) -> np.ndarray:
    """Centred moving-average speed ``(x[t+h] - x[t-h]) / (2 h dt)`` with h = window // 2; NaN where the
    window does not fit. ``[N, T + 1]``."""
    (x,) = _traces(x_m, names=["x_m"])
    h = int(window_steps) // 2
    if h < 1:
        raise ValueError(f"window_steps={window_steps} must be >= 2")
    v = np.full_like(x, np.nan)
    if x.shape[1] > 2 * h:
        v[:, h:-h] = (x[:, 2 * h:] - x[:, :-2 * h]) / (2 * h * dt_s)
    return v


def tracking_errors(x_m, terminated, commanded_mps, dt_s, window_steps, warmup_steps) -> dict:
    """RMSE, mean error (actual - commanded; negative = lagging behind a rising command) and max |error| of
    the smoothed speed against the command, after the warm-up and before any fall; and whether it fell."""
    x, term, cmd = _traces(x_m, terminated, commanded_mps, names=["x_m", "terminated", "commanded_mps"])
    v = smoothed_speed(x, dt_s, window_steps)
    T = x.shape[1] - 1
    t = np.arange(T + 1)[None, :]
    h = int(window_steps) // 2
    ok = (t >= int(warmup_steps)) & (t + h < fall_step(term)[:, None]) & np.isfinite(v)
    err = np.where(ok, v - cmd, np.nan)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # trials with nothing to compare give NaN
        return {"rmse_mps": np.sqrt(np.nanmean(err ** 2, axis=1)), "mean_error_mps": np.nanmean(err, axis=1),
                "max_abs_error_mps": np.nanmax(np.abs(err), axis=1), "n_steps_compared": ok.sum(axis=1),
                "fell": fall_step(term) <= T}


# ------------------------------------------------------------------------------------------ imitation
def analysed_steps(terminated, warmup_steps, end_steps=None) -> np.ndarray:
    """The steps an imitation metric uses: after the warm-up, before the fall (and before ``end_steps`` [N]
    when given, e.g. the goal step). ``[N, T + 1]`` bool."""
    (term,) = _traces(terminated, names=["terminated"])
    T = term.shape[1] - 1
    t = np.arange(T + 1)[None, :]
    ok = (t >= int(warmup_steps)) & (t < fall_step(term)[:, None])
    if end_steps is not None:
        ok &= t < np.asarray(end_steps)[:, None]
    return ok


def phase_bin(phase, n_bins=N_PHASE_BINS) -> np.ndarray:
    """Bin index ``0..n_bins-1`` of phases (cycles, wrapped to [0, 1))."""
    return np.minimum((np.mod(np.asarray(phase, float), 1.0) * n_bins).astype(np.int64), n_bins - 1)


def bin_centres(n_bins=N_PHASE_BINS) -> np.ndarray:
    return (np.arange(n_bins) + 0.5) / n_bins


def phase_binned(values, phase, valid, n_bins=N_PHASE_BINS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, SD ``[n_bins, J]`` and count ``[n_bins]`` of ``values [N, T + 1, J]`` over the ``valid [N, T + 1]``
    steps, binned by ``phase [N, T + 1]``; NaN in bins without a step."""
    v = np.asarray(values, float)
    ph, ok = np.asarray(phase, float), np.asarray(valid, bool)
    if v.ndim != 3 or v.shape[:2] != ph.shape or ph.shape != ok.shape:
        raise ValueError(f"values {v.shape} must be [N, T + 1, J] over phase and valid of shape [N, T + 1]; "
                         f"got phase {ph.shape}, valid {ok.shape}")
    b = phase_bin(ph[ok], n_bins)
    x = v[ok]
    count = np.bincount(b, minlength=n_bins).astype(float)
    s1 = np.stack([np.bincount(b, weights=x[:, j], minlength=n_bins) for j in range(v.shape[2])], axis=1)
    s2 = np.stack([np.bincount(b, weights=x[:, j] ** 2, minlength=n_bins) for j in range(v.shape[2])], axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count[:, None] > 0, s1 / np.maximum(count, 1)[:, None], np.nan)
        var = np.where(count[:, None] > 0, s2 / np.maximum(count, 1)[:, None] - mean ** 2, np.nan)
    return mean, np.sqrt(np.maximum(var, 0.0)), count


def rmse_deg(actual_rad, target_rad, axis=0) -> np.ndarray:
    """RMSE in degrees along ``axis`` over the entries where both are finite (NaN if none)."""
    a, t = np.asarray(actual_rad, float), np.asarray(target_rad, float)
    if a.shape != t.shape:
        raise ValueError(f"actual {a.shape} and target {t.shape} angles differ in shape")
    e = np.where(np.isfinite(a) & np.isfinite(t), a - t, np.nan)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.degrees(np.sqrt(np.nanmean(e ** 2, axis=axis)))


def leg_kinds(per_joint_deg) -> dict[str, float]:
    """Six per-joint values (gait order: right hip, knee, ankle, left hip, knee, ankle) -> {hip, knee, ankle}:
    the mean of the two legs."""
    v = np.asarray(per_joint_deg, float)
    if v.shape != (6,):
        raise ValueError(f"expected 6 leg-joint values in gait order, got shape {v.shape}")
    return {k: float((v[i] + v[3 + i]) / 2.0) for i, k in enumerate(LEG_JOINT_KINDS)}


def torso_pitch_deg(pitch_rad, valid) -> dict[str, float]:
    """Mean |pitch|, signed mean and peak |pitch| (deg) over the ``valid`` steps of ``pitch_rad [N, T + 1]``."""
    p, ok = np.asarray(pitch_rad, float), np.asarray(valid, bool)
    if p.shape != ok.shape:
        raise ValueError(f"pitch {p.shape} and valid {ok.shape} differ in shape")
    if not ok.any():
        return {"mean_abs": math.nan, "mean": math.nan, "peak_abs": math.nan}
    d = np.degrees(p[ok])
    return {"mean_abs": float(np.mean(np.abs(d))), "mean": float(np.mean(d)), "peak_abs": float(np.max(np.abs(d)))}
