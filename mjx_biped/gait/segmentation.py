"""From one read C3D trial to gait cycles: the paper's pipeline (gap filling, low-pass, sagittal angles, cycles
between right foot strikes), whose records fill a :class:`mjx_biped.gait.cycles.GaitCorpus` through
:func:`corpus_from_trials`.

:func:`read_gait_trial` = :func:`mjx_biped.gait.c3d.read_c3d` + :func:`gait_cycles` -> :class:`TrialCycles`.
File layout, marker labels, units and time base are those of :mod:`mjx_biped.gait.c3d`; the filters are those of
:mod:`mjx_biped.gait.signals`.

Markers used and content checks
-------------------------------
The five segment markers of each side, and one trunk marker for the walking speed, the first present of
``GaitConfig.trunk_markers`` (default ``DEFAULT_TRUNK_MARKERS``), falling back on the midpoint of the two
trochanters. A trial missing markers, right foot strikes or leg lengths is rejected with one error naming all
of them; a thigh (FTC-FLE) of implausible length (not 0.2-0.7 m) is reported as a unit problem. Event times
written relative to the first frame instead of on the C3D clock are detected from the heel's position at the
strikes (:func:`event_time_shift`).

Sagittal angles (``GAIT_JOINTS`` order, robot convention of :mod:`mjx_biped.gait.conventions`)
-------------------------------------------------------------------------------------------
The lab's vertical ``u`` is the lab axis (with sign) closest to the mean trochanter-minus-malleolus vector;
the progression ``p`` is the horizontal part of the trunk marker's displacement over the trial (so a subject
walking along -x or +y is fine; the lab need not be aligned with the walkway). Every segment vector is
projected on (p, u): forward coordinate ``a``, upward ``b``. Then, as the authors' code does:

* thigh = atan2(a, -b) of FTC -> FLE (0 = hanging straight down, > 0 = knee ahead of the hip);
  hip = thigh (the robot's hip angle with an upright torso);
* shank = atan2(a, -b) of FLE -> FAL; knee = shank - thigh (negative in flexion);
* foot pitch = atan2(b, a) of FCC -> FM1 (> 0 toes up); ankle = foot pitch - shank - ankle_offset
  (> 0 dorsiflexion).

Ankle zero (offset convention): ankle = 0 when the calcaneus -> M1 vector is at right angles to the shank,
i.e. the foot vector rotated by 90 deg from the shank's distal direction. The FCC -> FM1 line is not the
foot's functional axis (the calcaneus marker sits higher on the heel than the M1 marker on the forefoot), so
a neutral standing foot reads a few degrees from zero; ``ankle_offset_rad`` (right, left), subtracted, is
0 by default (the paper's geometric zero). :func:`static_ankle_offset` measures it from a subject's static
trial (``*_ST.c3d``), making the standing posture the zero -- an option, not the default.

Pipeline per trial (:class:`GaitConfig`)
----------------------------------------
1. Gaps of at most ``max_gap_s`` (default 0.1 s) inside a marker trajectory are filled
   (:func:`~mjx_biped.gait.signals.fill_gaps`); longer gaps stay missing, and any cycle they touch is rejected
   (the reason names the marker).
2. Zero-phase Butterworth low-pass of the marker trajectories (:func:`~mjx_biped.gait.signals.lowpass`), order
   ``filter_order`` = 4, cut-off ``cutoff_hz`` (5 Hz as in the paper; the authors' code uses 4 Hz).
3. Angles at the point rate, then down-sampled to ``rate_hz`` (default 10 Hz; ``None`` keeps the point rate).
4. Cycles between consecutive RIGHT foot strikes (events inside the recording). A cycle is kept when its
   period lies in [``min_period_s``, ``max_period_s``], it holds at most one left foot strike (two mean a
   missed right strike), and the down-sampled angles are valid from one sample before to one after it.
   Each cycle is resampled to ``N_SAMPLES`` = 32 phase samples (sample j at phase j / 32, phase 0 = right
   foot strike) by a cubic spline on time through the down-sampled samples around it.
5. Period = difference of the two event times; speed = trunk-marker (filtered) displacement along ``p``
   between the two strikes / period.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
from scipy.interpolate import CubicSpline

from mjx_biped.gait.c3d import (DEFAULT_TRUNK_MARKERS, FOOT_STRIKE, SEGMENT_MARKERS, SIDES, C3DGaitError, C3DTrial,
                                read_c3d, subject_leg_lengths)
from mjx_biped.gait.conventions import LEFT, RIGHT, clinical_to_robot_rad
from mjx_biped.gait.cycles import N_JOINTS, N_SAMPLES, GaitCorpus
from mjx_biped.gait.signals import fill_gaps, interp_at, lowpass

TROCHANTER_MIDPOINT = "mid(R_FTC,L_FTC)"
THIGH_LENGTH_RANGE_M = (0.2, 0.7)


# --------------------------------------------------------------------------------------------------
# Event times
# --------------------------------------------------------------------------------------------------
def _strikes_inside(trial: C3DTrial, shift: float) -> np.ndarray:
    if trial.n_frames == 0:
        return np.zeros(0)
    t = trial.time_s
    s = trial.event_times(FOOT_STRIKE, "Right") + shift
    return s[(s >= t[0] - 1e-9) & (s <= t[-1] + 1e-9)]


def event_time_shift(trial: C3DTrial, heel_forward: np.ndarray | None = None) -> float:
    """Offset (s) to add to ``EVENT:TIMES`` to put them on the trial's time base.

    0 for the C3D convention (event times on the clock of the frames: ``first_frame / rate`` at the first
    sample). Some exporters write times relative to the first stored frame; the shift ``first_frame / rate``
    is chosen instead when fewer than two right foot strikes fall inside the recording on the C3D clock
    but at least two do relative to its first frame, or, given ``heel_forward`` (per frame: how far the
    right heel is ahead of the trunk along the progression, m), when the heel is clearly further ahead at
    the shifted strikes (> 5 cm on average) -- at a true foot strike the heel is well ahead of the trunk.
    """
    if trial.n_frames == 0 or trial.first_frame == 0:
        return 0.0
    rel = float(trial.time_s[0])
    n_abs, n_rel = _strikes_inside(trial, 0.0).size, _strikes_inside(trial, rel).size
    if n_abs < 2 or n_rel < 2:
        return rel if n_abs < 2 <= n_rel else 0.0
    if heel_forward is None:
        return 0.0
    score = [np.nanmean(interp_at(trial.time_s[0], trial.rate_hz, heel_forward, _strikes_inside(trial, sh)))
             for sh in (0.0, rel)]
    return rel if np.isfinite(score[1]) and (not np.isfinite(score[0]) or score[1] > score[0] + 0.05) else 0.0


# --------------------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------------------
def vertical_axis(trial_markers: dict[str, np.ndarray], path="<trial>") -> np.ndarray:
    """The lab axis (unit vector with sign) closest to the mean trochanter-minus-malleolus direction."""
    vecs = [trial_markers[f"{s}_FTC"] - trial_markers[f"{s}_FAL"] for s in SIDES]
    mean = np.nanmean(np.concatenate(vecs, axis=0), axis=0)
    if not np.all(np.isfinite(mean)) or np.linalg.norm(mean) < 0.2:
        raise C3DGaitError(path, "cannot find the vertical: trochanter-malleolus vectors are missing or short")
    k = int(np.argmax(np.abs(mean)))
    u = np.zeros(3)
    u[k] = math.copysign(1.0, mean[k])
    if abs(mean[k]) / np.linalg.norm(mean) < math.cos(math.radians(30.0)):
        raise C3DGaitError(path, f"legs not within 30 deg of a lab axis (mean trochanter-malleolus {mean})")
    return u


def sagittal_angles(markers: dict[str, np.ndarray], progression, vertical,
                    ankle_offset_rad: Sequence[float] = (0.0, 0.0)) -> np.ndarray:
    """Six sagittal angles ``[..., 6]`` (robot convention, ``GAIT_JOINTS`` order) from marker positions.

    ``markers`` maps ``R_FTC`` ... ``L_FM1`` to ``[..., 3]`` arrays; ``progression`` and ``vertical`` are
    unit vectors spanning the sagittal plane. See the module docstring for the definitions.
    """
    p = np.asarray(progression, dtype=np.float64)
    u = np.asarray(vertical, dtype=np.float64)
    out = []
    for side, offset in zip(SIDES, ankle_offset_rad):
        def seg(a, b):
            v = markers[f"{side}_{b}"] - markers[f"{side}_{a}"]
            return v @ p, v @ u

        fa, fb = seg("FTC", "FLE")
        sa, sb = seg("FLE", "FAL")
        ca, cb = seg("FCC", "FM1")
        thigh = np.arctan2(fa, -fb)
        shank = np.arctan2(sa, -sb)
        foot = np.arctan2(cb, ca)
        # clinical sagittal angles (flexion / dorsiflexion positive), hip in the lab frame
        hip_c = thigh
        knee_c = thigh - shank
        ankle_c = np.angle(np.exp(1j * (foot - shank - offset)))  # wrap to (-pi, pi]
        out.append(clinical_to_robot_rad(np.rad2deg(hip_c), np.rad2deg(knee_c), np.rad2deg(ankle_c)))
    q = np.concatenate(out, axis=-1)
    assert q.shape[-1] == N_JOINTS
    return q


# --------------------------------------------------------------------------------------------------
# The gait pipeline
# --------------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class GaitConfig:
    cutoff_hz: float = 5.0
    filter_order: int = 4
    rate_hz: float | None = 10.0
    max_gap_s: float = 0.1
    min_period_s: float = 0.4
    max_period_s: float = 4.0
    min_progression_m: float = 0.3
    trunk_markers: tuple[str, ...] = DEFAULT_TRUNK_MARKERS

    def __post_init__(self):
        if not self.cutoff_hz > 0:
            raise ValueError(f"GaitConfig.cutoff_hz must be > 0, got {self.cutoff_hz}")
        if self.rate_hz is not None and not self.rate_hz > 0:
            raise ValueError(f"GaitConfig.rate_hz must be > 0 or None, got {self.rate_hz}")
        if self.filter_order < 1 or self.max_gap_s < 0 or not 0 < self.min_period_s < self.max_period_s:
            raise ValueError(f"invalid GaitConfig {self}")


@dataclasses.dataclass(frozen=True, eq=False)
class TrialCycles:
    """The gait cycles of one trial (fields as in :class:`GaitCorpus`, plus what was rejected and why)."""

    path: str
    subject: str
    trial: str
    cycles_rad: np.ndarray  # [n, 32, 6]
    period_s: np.ndarray  # [n]
    speed_mps: np.ndarray  # [n]
    start_s: np.ndarray  # [n] time of the cycle's first right foot strike
    leg_length_m: np.ndarray  # [2] (right, left)
    rejected: tuple[str, ...]  # one reason per rejected cycle
    info: dict

    def __len__(self) -> int:
        return int(self.cycles_rad.shape[0])


def _required_markers() -> list[str]:
    return [f"{s}_{m}" for s in SIDES for m in SEGMENT_MARKERS]


def _check_gait_content(trial: C3DTrial) -> None:
    """Collect every missing marker / event / parameter into one error."""
    problems = []
    missing = [m for m in _required_markers() if trial.marker(m) is None]
    empty = [m for m in _required_markers() if m not in missing and not np.isfinite(trial.marker(m)).any()]
    if missing or empty:
        shown = ", ".join(trial.labels[:12]) + (", ..." if trial.n_points > 12 else "")
        parts = []
        if missing:
            parts.append(f"missing gait markers: {', '.join(missing)}")
        if empty:
            parts.append(f"gait markers without any valid sample: {', '.join(empty)}")
        problems.append("; ".join(parts) + f" (the file has {trial.n_points} points: {shown})")
    inside = _strikes_inside(trial, event_time_shift(trial))
    if inside.size < 2:
        kinds = sorted({f"{e.label}/{e.context}" for e in trial.events})
        problems.append(
            f"missing gait events: {inside.size} '{FOOT_STRIKE}' event(s) with context 'Right' inside the "
            f"recording, at least 2 needed for one cycle (EVENT group has {len(trial.events)} events"
            + (f": {', '.join(kinds)}" if kinds else "") + ")")
    try:
        subject_leg_lengths(trial)
    except C3DGaitError as e:
        problems.append(e.problem)
    if problems:
        raise C3DGaitError(trial.path, "; ".join(problems))


def gait_cycles(trial: C3DTrial, config: GaitConfig = GaitConfig(), *, subject: str | None = None,
                trial_name: str | None = None, ankle_offset_rad: Sequence[float] = (0.0, 0.0)) -> TrialCycles:
    """Run the module's pipeline on a read trial. Raises :class:`C3DGaitError` if nothing usable remains."""
    path = trial.path
    _check_gait_content(trial)
    legs, leg_note = subject_leg_lengths(trial)
    rate = trial.rate_hz
    if not config.cutoff_hz < rate / 2:
        raise C3DGaitError(path, f"cut-off {config.cutoff_hz} Hz is not below the Nyquist frequency of the "
                                 f"{rate:g} Hz point rate")
    max_gap = int(round(config.max_gap_s * rate))

    # trunk marker for speed / progression
    trunk_name, trunk_raw = TROCHANTER_MIDPOINT, None
    for name in config.trunk_markers:
        m = trial.marker(name)
        if m is not None and np.isfinite(m[:, 0]).mean() >= 0.5:
            trunk_name, trunk_raw = name, m
            break
    if trunk_raw is None:
        trunk_raw = 0.5 * (trial.marker("R_FTC") + trial.marker("L_FTC"))

    names = _required_markers()
    raw = {n: trial.marker(n) for n in names}
    filt = {n: lowpass(fill_gaps(raw[n], max_gap), rate, config.cutoff_hz, config.filter_order) for n in names}
    trunk = lowpass(fill_gaps(trunk_raw, max_gap), rate, config.cutoff_hz, config.filter_order)

    thigh_len = np.nanmedian(np.linalg.norm(filt["R_FTC"] - filt["R_FLE"], axis=-1))
    if not (THIGH_LENGTH_RANGE_M[0] <= thigh_len <= THIGH_LENGTH_RANGE_M[1]):
        raise C3DGaitError(path, f"implausible thigh (R_FTC-R_FLE) length {thigh_len:.3g} m with POINT:UNITS "
                                 f"{trial.units!r}: wrong units?")
    u = vertical_axis(filt, path)
    ok = np.flatnonzero(np.all(np.isfinite(trunk), axis=-1))
    if ok.size < 2:
        raise C3DGaitError(path, f"trunk marker {trunk_name} has no valid samples")
    disp = trunk[ok[-1]] - trunk[ok[0]]
    horiz = disp - (disp @ u) * u
    if np.linalg.norm(horiz) < config.min_progression_m:
        raise C3DGaitError(path, f"no forward progression: trunk marker {trunk_name} moved "
                                 f"{np.linalg.norm(horiz):.2f} m horizontally (< {config.min_progression_m} m)")
    p = horiz / np.linalg.norm(horiz)

    q = sagittal_angles(filt, p, u, ankle_offset_rad)  # [F, 6]
    t0 = trial.time_s[0]
    if config.rate_hz is None or config.rate_hz >= rate:
        ds_rate, t_ds, q_ds = rate, trial.time_s, q
    else:
        ds_rate = float(config.rate_hz)
        t_ds = t0 + np.arange(int(np.floor((trial.n_frames - 1) / rate * ds_rate + 1e-9)) + 1) / ds_rate
        q_ds = interp_at(t0, rate, q, t_ds)
    h = 1.0 / ds_rate

    heel_forward = (filt["R_FCC"] - trunk) @ p
    shift = event_time_shift(trial, heel_forward)
    strikes = trial.event_times(FOOT_STRIKE, "Right") + shift
    t_end = trial.time_s[-1]
    strikes = strikes[(strikes >= t0) & (strikes <= t_end)]
    left_strikes = trial.event_times(FOOT_STRIKE, "Left") + shift
    phase = np.arange(N_SAMPLES) / N_SAMPLES

    cycles, periods, speeds, starts, rejected = [], [], [], [], []
    for k, (ts, te) in enumerate(zip(strikes[:-1], strikes[1:])):
        T = te - ts
        tag = f"cycle {k} ({ts:.2f}-{te:.2f} s)"
        if not config.min_period_s <= T <= config.max_period_s:
            rejected.append(f"{tag}: period {T:.2f} s outside [{config.min_period_s}, {config.max_period_s}] s")
            continue
        n_left = int(np.sum((left_strikes > ts) & (left_strikes < te)))
        if n_left > 1:
            rejected.append(f"{tag}: {n_left} left foot strikes inside (a right foot strike is missing)")
            continue
        win = (t_ds >= ts - 2 * h - 1e-9) & (t_ds <= te + 2 * h + 1e-9)
        tw = t_ds[win]
        if tw.size < 4 or tw[0] > ts - h + 1e-9 or tw[-1] < te + h - 1e-9:
            rejected.append(f"{tag}: too close to the edge of the recording")
            continue
        qw = q_ds[win]
        if not np.all(np.isfinite(qw)):
            sl = (trial.time_s >= tw[0] - h) & (trial.time_s <= tw[-1] + h)
            bad = [n for n in names if not np.all(np.isfinite(filt[n][sl]))]
            gaps = [n for n in bad if not np.all(np.isfinite(raw[n][sl]))]
            rejected.append(f"{tag}: marker gap longer than {config.max_gap_s} s in "
                            f"{', '.join(gaps or bad) or 'the angles'}")
            continue
        pos = interp_at(t0, rate, trunk, np.array([ts, te]))
        if not np.all(np.isfinite(pos)):
            rejected.append(f"{tag}: trunk marker {trunk_name} missing at a foot strike")
            continue
        cycles.append(CubicSpline(tw, qw, axis=0)(ts + phase * T))
        periods.append(T)
        speeds.append(float((pos[1] - pos[0]) @ p) / T)
        starts.append(ts)

    if not cycles:
        why = "; ".join(rejected) if rejected else f"{strikes.size} right foot strike(s) inside the recording"
        raise C3DGaitError(path, f"no usable gait cycle: {why}")
    stem = Path(path).stem
    info = dict(point_rate_hz=rate, units=trial.units, trunk_marker=trunk_name, vertical=u.tolist(),
                progression=p.tolist(), leg_lengths=leg_note, n_right_strikes=int(strikes.size),
                event_time_shift_s=shift,
                heel_ahead_at_strike_m=float(np.nanmean(interp_at(t0, rate, heel_forward, strikes))),
                ankle_offset_rad=[float(a) for a in ankle_offset_rad])
    return TrialCycles(path=str(path), subject=subject if subject is not None else Path(path).parent.name,
                       trial=trial_name if trial_name is not None else stem,
                       cycles_rad=np.stack(cycles), period_s=np.asarray(periods), speed_mps=np.asarray(speeds),
                       start_s=np.asarray(starts), leg_length_m=legs, rejected=tuple(rejected), info=info)


def read_gait_trial(path, config: GaitConfig = GaitConfig(), *, subject: str | None = None,
                    trial_name: str | None = None, ankle_offset_rad: Sequence[float] = (0.0, 0.0)) -> TrialCycles:
    """:func:`read_c3d` + :func:`gait_cycles`. Subject defaults to the parent folder, trial to the file stem."""
    return gait_cycles(read_c3d(path), config, subject=subject, trial_name=trial_name,
                       ankle_offset_rad=ankle_offset_rad)


def static_ankle_offset(path, max_gap_s: float = 0.1) -> np.ndarray:
    """(right, left) median ankle angle (rad, geometric zero) in a static standing trial (``*_ST.c3d``).

    Pass it as ``ankle_offset_rad`` to make the standing posture the ankle's zero. The progression
    direction of a static trial is the mean horizontal heel -> toe direction of both feet.
    """
    trial = read_c3d(path)
    missing = [m for m in _required_markers() if trial.marker(m) is None]
    if missing:
        raise C3DGaitError(path, f"missing gait markers for the static ankle offset: {', '.join(missing)}")
    max_gap = int(round(max_gap_s * trial.rate_hz))
    mk = {m: fill_gaps(trial.marker(m), max_gap) for m in _required_markers()}
    u = vertical_axis(mk, path)
    foot = np.nanmean(np.concatenate([mk[f"{s}_FM1"] - mk[f"{s}_FCC"] for s in SIDES]), axis=0)
    horiz = foot - (foot @ u) * u
    if not np.all(np.isfinite(horiz)) or np.linalg.norm(horiz) < 0.05:
        raise C3DGaitError(path, "static trial: cannot find the feet's direction (FCC -> FM1)")
    q = sagittal_angles(mk, horiz / np.linalg.norm(horiz), u)
    ankles = q[:, [RIGHT.start + 2, LEFT.start + 2]]
    if not np.isfinite(ankles).any(axis=0).all():
        raise C3DGaitError(path, "static trial: no frame with all foot and shank markers")
    return np.nanmedian(ankles, axis=0)


def corpus_from_trials(trials: Iterable[TrialCycles], metadata: dict) -> GaitCorpus:
    """Concatenate trials into a :class:`GaitCorpus` (one record per cycle)."""
    trials = list(trials)
    n = [len(t) for t in trials]
    cat = (lambda xs, shape: np.concatenate(xs) if xs else np.zeros(shape))
    return GaitCorpus(
        cycles_rad=cat([t.cycles_rad for t in trials], (0, N_SAMPLES, N_JOINTS)),
        period_s=cat([t.period_s for t in trials], (0,)),
        speed_mps=cat([t.speed_mps for t in trials], (0,)),
        leg_length_m=cat([np.repeat(t.leg_length_m[None], k, axis=0) for t, k in zip(trials, n)], (0, 2)),
        subject=np.asarray([t.subject for t, k in zip(trials, n) for _ in range(k)], dtype=str),
        trial=np.asarray([t.trial for t, k in zip(trials, n) for _ in range(k)], dtype=str),
        metadata=dict(metadata))


__all__ = ["GaitConfig", "TrialCycles", "read_gait_trial", "gait_cycles", "sagittal_angles", "vertical_axis",
           "static_ankle_offset", "corpus_from_trials", "event_time_shift"]
