"""Motion-capture reader: one C3D walking trial of the Schreiber & Moissenet (2019) dataset -> gait cycles.

Dataset layout (see ``shared/data/README.md``): ``<subject>/<subject>_C<k>_<nn>.c3d``, ISB marker labels,
an ``EVENT`` group with "Foot Strike" / "Foot Off" in the "Left" / "Right" contexts, and a ``SUBJECT``
group holding the leg lengths. This module reads one trial; :mod:`mjx_biped.gait.corpus` walks a folder.

Two levels
----------
* :func:`read_c3d` -> :class:`C3DTrial`: low-level access through ezc3d (point labels, rate, frame count,
  marker trajectories in metres, events, parameters). Works on any C3D file.
* :func:`read_gait_trial` / :func:`gait_cycles` -> :class:`TrialCycles`: the paper's pipeline, whose
  records fill a :class:`mjx_biped.gait.cycles.GaitCorpus` through :func:`corpus_from_trials`.

What is read, and the units assumed
-----------------------------------
* Markers (labels matched case-insensitively, a ``Subject:`` prefix ignored), per side ``R_`` / ``L_``:
  ``FTC`` greater trochanter, ``FLE`` lateral femoral epicondyle, ``FAL`` lateral malleolus, ``FCC``
  calcaneus, ``FM1`` first metatarsal head; and one trunk marker for the walking speed, the first present
  of ``GaitConfig.trunk_markers`` (``SJN`` jugular notch, ``SXS`` xiphoid, ``CV7``, ``TV2``, ...), falling
  back on the midpoint of the two trochanters. ``POINT:UNITS`` gives mm / cm / m (missing: mm, the C3D
  default); a thigh (FTC-FLE) of implausible length (not 0.2-0.7 m) is reported as a unit problem. A sample
  is missing when it is NaN (ezc3d's mark for a negative residual) or exactly (0, 0, 0).
* Point rate ``POINT:RATE``; time of sample ``i`` is ``(first_frame + i) / rate`` with ezc3d's 0-based
  ``header.points.first_frame`` -- the time base of ``EVENT:TIMES`` (row 0 minutes, row 1 seconds), so
  event times need no shift for cropped trials (times written relative to the first frame are detected
  from the heel's position at the strikes, see :func:`event_time_shift`). Event labels / contexts match
  ignoring case, spaces and underscores.
* Leg lengths from ``SUBJECT``: the Rehazenter layout ``SUBJECT:LABELS`` / ``SUBJECT:VALUES`` (labels
  ``R_legLength`` / ``L_legLength``), else parameters named ``SUBJECT:R_LEGLENGTH`` / ``L_LEGLENGTH``, else
  Plug-in-Gait's ``PROCESSING:RLegLength`` / ``LLegLength``. Unit: a value above 10 is taken as millimetres
  (converted to m), a value below 10 as metres (whatever ``UNITS`` says: clinical exports mix them); the
  result must lie in 0.5-1.3 m, otherwise the trial is rejected.
* Frames present vs ``POINT:FRAMES``: fewer means the file is truncated (ezc3d reads the rest silently).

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
1. Gaps of at most ``max_gap_s`` (default 0.1 s) inside a marker trajectory are filled by a cubic spline;
   longer gaps stay missing, and any cycle they touch is rejected (the reason names the marker).
2. Zero-phase Butterworth low-pass of the marker trajectories, order ``filter_order`` = 4, cut-off
   ``cutoff_hz`` (5 Hz as in the paper; the authors' code uses 4 Hz), as second-order sections run forward
   and backward (``scipy.signal.butter(..., output="sos")`` + ``sosfiltfilt``: the same filter as ``butter``
   + ``filtfilt``, numerically safer at low cut-off / rate ratios), on each contiguous valid stretch.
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
import re
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
from scipy import signal
from scipy.interpolate import CubicSpline

from mjx_biped.gait.conventions import GAIT_JOINTS, LEFT, RIGHT, clinical_to_robot_rad
from mjx_biped.gait.cycles import N_JOINTS, N_SAMPLES, GaitCorpus

SIDES = ("R", "L")
SEGMENT_MARKERS = ("FTC", "FLE", "FAL", "FCC", "FM1")
DEFAULT_TRUNK_MARKERS = ("SJN", "SXS", "CV7", "TV2", "TV8", "TV10", "TV12")
TROCHANTER_MIDPOINT = "mid(R_FTC,L_FTC)"
FOOT_STRIKE, FOOT_OFF = "Foot Strike", "Foot Off"
LEG_LENGTH_RANGE_M = (0.5, 1.3)
THIGH_LENGTH_RANGE_M = (0.2, 0.7)
_UNIT_SCALE = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}

DATASET_CITATION = (
    "Schreiber C., Moissenet F. (2019). A multimodal dataset of human gait at different walking speeds "
    "established on injury-free adult participants. Scientific Data 6:111. doi:10.1038/s41597-019-0124-4. "
    "Data: figshare doi:10.6084/m9.figshare.7734767")
DATASET_LICENCE = "CC BY 4.0 (https://creativecommons.org/licenses/by/4.0/)"


class C3DGaitError(ValueError):
    """A C3D file that cannot give gait cycles; the message names the file and what is missing."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


# --------------------------------------------------------------------------------------------------
# Low-level access
# --------------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class C3DEvent:
    label: str
    context: str
    time_s: float


def _norm(name: str) -> str:
    """Label / parameter key for matching: ``"Subj:R_FTC "`` -> ``"R_FTC"`` (upper case)."""
    return str(name).strip().rsplit(":", 1)[-1].strip().upper()


def _value(entry):
    return entry.get("value") if isinstance(entry, dict) else None


@dataclasses.dataclass(frozen=True, eq=False)
class C3DTrial:
    """One C3D file as read by ezc3d: points in metres ``[frames, points, 3]`` (NaN = missing)."""

    path: Path
    labels: tuple[str, ...]
    rate_hz: float
    first_frame: int
    points_m: np.ndarray
    units: str
    events: tuple[C3DEvent, ...]
    parameters: dict = dataclasses.field(repr=False)

    @property
    def n_frames(self) -> int:
        return int(self.points_m.shape[0])

    @property
    def n_points(self) -> int:
        return int(self.points_m.shape[1])

    @property
    def time_s(self) -> np.ndarray:
        return (self.first_frame + np.arange(self.n_frames)) / self.rate_hz

    def marker_index(self, name: str) -> int | None:
        key = _norm(name)
        for i, label in enumerate(self.labels):
            if _norm(label) == key:
                return i
        return None

    def marker(self, name: str) -> np.ndarray | None:
        """``[frames, 3]`` metres, or None if no point has this label."""
        i = self.marker_index(name)
        return None if i is None else self.points_m[:, i, :]

    def param(self, group: str, name: str):
        """Value of ``GROUP:NAME`` (case-insensitive), or None."""
        g = _find_key(self.parameters, group)
        if g is None:
            return None
        p = _find_key(self.parameters[g], name)
        return None if p is None else _value(self.parameters[g][p])

    def event_times(self, label: str, context: str) -> np.ndarray:
        """Sorted, de-duplicated times (s) of the events with this label and context (case, spaces and
        underscores ignored: "Foot Strike" = "foot_strike")."""
        lab, ctx = _event_key(label), _event_key(context)
        t = sorted(e.time_s for e in self.events if _event_key(e.label) == lab and _event_key(e.context) == ctx)
        out: list[float] = []
        for x in t:
            if not out or x - out[-1] > 1e-4:
                out.append(x)
        return np.asarray(out, dtype=np.float64)


def _event_key(s: str) -> str:
    return re.sub(r"[\s_]+", " ", str(s)).strip().lower()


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


def _find_key(d: dict, name: str):
    up = name.upper()
    for k in d:
        if k != "__METADATA__" and str(k).upper() == up:
            return k
    return None


def _as_str_list(v) -> list[str]:
    if v is None:
        return []
    if isinstance(v, str):
        return [v]
    return [str(x) for x in v]


def _read_events(params: dict) -> list[C3DEvent]:
    g = _find_key(params, "EVENT")
    if g is None:
        return []
    grp = params[g]

    def get(name):
        k = _find_key(grp, name)
        return None if k is None else _value(grp[k])

    labels, contexts = _as_str_list(get("LABELS")), _as_str_list(get("CONTEXTS"))
    times = get("TIMES")
    used = get("USED")
    if times is None or not labels:
        return []
    times = np.asarray(times, dtype=np.float64)
    if times.ndim == 1:
        times = times.reshape(2, -1, order="F") if times.size % 2 == 0 else times[None, :]
    t = times[0] * 60.0 + times[1] if times.shape[0] >= 2 else times[0]
    n = min(len(labels), t.shape[0])
    if used is not None and np.size(used):
        n = min(n, int(np.ravel(used)[0]))
    contexts = contexts + [""] * (n - len(contexts))
    return [C3DEvent(labels[i].strip(), contexts[i].strip(), float(t[i])) for i in range(n)]


def _header_frame_count(path: Path) -> int | None:
    """Frames declared by the raw C3D header (last - first + 1), or None when it cannot tell (ezc3d
    rewrites POINT:FRAMES to what it read, so a truncated file is only seen against the raw header)."""
    with open(path, "rb") as f:
        head = f.read(512)
        block = head[0]
        if block < 2:
            return None
        f.seek((block - 1) * 512)
        par = f.read(4)
    if len(par) < 4 or par[3] not in (84, 85, 86):
        return None
    order = ">" if par[3] == 86 else "<"  # 84 Intel, 85 DEC (16-bit little-endian), 86 MIPS (big-endian)
    first, last = np.frombuffer(head[6:10], dtype=f"{order}u2")
    n = int(last) - int(first) + 1
    return n if n > 0 and last < 65535 else None


def read_c3d(path) -> C3DTrial:
    """Read one C3D file with ezc3d; raise :class:`C3DGaitError` if it is missing, not C3D or truncated."""
    import ezc3d  # deferred: the rest of the package does not need it

    path = Path(path)
    if not path.is_file():
        raise C3DGaitError(path, "file does not exist")
    with open(path, "rb") as f:
        head = f.read(512)
    if len(head) < 512 or head[1] != 0x50:
        raise C3DGaitError(path, "not a C3D file (no C3D header: the second byte of the first 512-byte "
                                 "block must be 0x50)")
    try:
        c = ezc3d.c3d(str(path))
    except Exception as e:  # ezc3d raises OSError / RuntimeError on malformed files
        raise C3DGaitError(path, f"not a readable C3D file ({type(e).__name__}: {e})") from e
    params = c["parameters"]

    def param(group, name):
        g = _find_key(params, group)
        if g is None:
            return None
        k = _find_key(params[g], name)
        return None if k is None else _value(params[g][k])

    pts = np.asarray(c["data"]["points"], dtype=np.float64)  # [4, n_points, n_frames]
    n_frames = pts.shape[2] if pts.ndim == 3 else 0
    declared = _header_frame_count(path)
    if declared is not None and n_frames < declared:  # ezc3d silently reads what is there
        raise C3DGaitError(path, f"truncated C3D file: the header declares {declared} frames, the file holds "
                                 f"{n_frames}")
    rate = param("POINT", "RATE")
    rate = float(np.ravel(rate)[0]) if rate is not None and np.size(rate) else float(
        c["header"]["points"]["frame_rate"])
    if not rate > 0:
        raise C3DGaitError(path, f"POINT:RATE is {rate}: no point rate")
    units = _as_str_list(param("POINT", "UNITS"))
    unit = units[0].strip().lower() if units and units[0].strip() else "mm"
    if unit not in _UNIT_SCALE:
        raise C3DGaitError(path, f"POINT:UNITS is {unit!r}: expected mm, cm or m")
    labels = _as_str_list(param("POINT", "LABELS"))
    n_points = pts.shape[1] if pts.ndim == 3 else 0
    # long label lists continue in LABELS2, LABELS3, ...
    k = 2
    while len(labels) < n_points and param("POINT", f"LABELS{k}") is not None:
        labels += _as_str_list(param("POINT", f"LABELS{k}"))
        k += 1
    labels = (labels + [f"point{i}" for i in range(len(labels), n_points)])[:n_points]
    xyz = np.transpose(pts[:3], (2, 1, 0)) * _UNIT_SCALE[unit] if n_points else np.zeros((n_frames, 0, 3))
    xyz = np.where(np.all(xyz == 0.0, axis=-1, keepdims=True), np.nan, xyz)
    return C3DTrial(path=path, labels=tuple(labels), rate_hz=rate,
                    first_frame=int(c["header"]["points"]["first_frame"]), points_m=xyz, units=unit,
                    events=tuple(_read_events(params)), parameters=params)


def subject_leg_lengths(trial: C3DTrial) -> tuple[np.ndarray, str]:
    """(right, left) leg lengths in metres and a note on where they came from and the unit assumed."""
    found: dict[str, float] = {}
    where = ""
    labels = _as_str_list(trial.param("SUBJECT", "LABELS"))
    values = trial.param("SUBJECT", "VALUES")
    if labels and values is not None:
        vals = np.ravel(np.asarray(values, dtype=np.float64))
        for side in SIDES:
            for i, lab in enumerate(labels):
                if lab.strip().upper() == f"{side}_LEGLENGTH" and i < vals.size:
                    found[side] = float(vals[i])
        where = "SUBJECT:LABELS/VALUES"
    if len(found) < 2:
        for group, names in (("SUBJECT", ("{s}_LEGLENGTH", "{s}LEGLENGTH")), ("PROCESSING", ("{s}LEGLENGTH",))):
            for side in SIDES:
                for pattern in names:
                    v = trial.param(group, pattern.format(s=side))
                    if side not in found and v is not None and np.size(v):
                        found[side] = float(np.ravel(v)[0])
                        where = f"{group}:{pattern.format(s=side)}"
    if len(found) < 2:
        raise C3DGaitError(trial.path, "missing SUBJECT leg lengths: no R_legLength / L_legLength in "
                                       "SUBJECT:LABELS/VALUES, SUBJECT:R_LEGLENGTH or PROCESSING:RLegLength")
    out, units = [], []
    for side in SIDES:
        v = found[side]
        mm = v > 10.0
        m = v * 1e-3 if mm else v
        units.append("mm" if mm else "m")
        if not (LEG_LENGTH_RANGE_M[0] <= m <= LEG_LENGTH_RANGE_M[1]):
            raise C3DGaitError(trial.path, f"implausible {side}_legLength {v:g} (read as {m:.3f} m, assuming mm "
                                           f"above 10 and m below; expected {LEG_LENGTH_RANGE_M} m)")
        out.append(m)
    return np.asarray(out), f"{where} in {'/'.join(units)}"


# --------------------------------------------------------------------------------------------------
# Signal processing helpers
# --------------------------------------------------------------------------------------------------
def _runs(valid: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of the runs of True."""
    v = np.concatenate([[False], np.asarray(valid, bool), [False]])
    d = np.diff(v.astype(np.int8))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def fill_gaps(x: np.ndarray, max_gap: int) -> np.ndarray:
    """Fill interior NaN runs of at most ``max_gap`` samples by a cubic spline, per column of ``[F, ...]``."""
    x = np.array(x, dtype=np.float64, copy=True)
    flat = x.reshape(x.shape[0], -1)
    idx = np.arange(x.shape[0])
    for j in range(flat.shape[1]):
        col = flat[:, j]
        ok = np.isfinite(col)
        if ok.all() or ok.sum() < 4:
            continue
        gaps = [(a, b) for a, b in _runs(~ok) if a > 0 and b < len(col) and b - a <= max_gap]
        if not gaps:
            continue
        spline = CubicSpline(idx[ok], col[ok])
        for a, b in gaps:
            col[a:b] = spline(idx[a:b])
    return flat.reshape(x.shape)


def lowpass(x: np.ndarray, rate_hz: float, cutoff_hz: float, order: int = 4) -> np.ndarray:
    """Zero-phase Butterworth low-pass along axis 0, on each contiguous finite stretch (others stay NaN)."""
    if not 0 < cutoff_hz < rate_hz / 2:
        raise ValueError(f"cut-off {cutoff_hz} Hz must lie in (0, {rate_hz / 2}) Hz for a rate of {rate_hz} Hz")
    sos = signal.butter(order, cutoff_hz, btype="low", fs=rate_hz, output="sos")
    x = np.asarray(x, dtype=np.float64)
    out = np.full_like(x, np.nan)
    flat, res = x.reshape(x.shape[0], -1), out.reshape(x.shape[0], -1)
    padlen = 3 * (2 * sos.shape[0] + 1)
    for j in range(flat.shape[1]):
        for a, b in _runs(np.isfinite(flat[:, j])):
            if b - a > padlen:
                res[a:b, j] = signal.sosfiltfilt(sos, flat[a:b, j], padlen=padlen)
    return out


def interp_at(t0: float, rate_hz: float, x: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Linear interpolation of samples ``x[i]`` at ``t0 + i / rate`` to times ``t``; NaN out of range or
    next to a missing sample."""
    t = np.asarray(t, dtype=np.float64)
    r = (t - t0) * rate_hz
    i0 = np.floor(r + 1e-9).astype(np.int64)
    w = np.clip(r - i0, 0.0, 1.0)
    inside = (i0 >= 0) & (i0 < x.shape[0]) & ((i0 < x.shape[0] - 1) | (w < 1e-6))
    i0c = np.clip(i0, 0, x.shape[0] - 1)
    i1c = np.clip(i0 + 1, 0, x.shape[0] - 1)
    w = w.reshape(w.shape + (1,) * (x.ndim - 1))
    x1 = np.where(w < 1e-6, x[i0c], x[i1c])
    y = (1.0 - w) * x[i0c] + w * x1
    y[~inside] = np.nan
    return y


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


__all__ = ["C3DGaitError", "C3DEvent", "C3DTrial", "GaitConfig", "TrialCycles", "read_c3d", "read_gait_trial",
           "gait_cycles", "sagittal_angles", "subject_leg_lengths", "static_ankle_offset", "corpus_from_trials",
           "fill_gaps", "lowpass", "interp_at", "vertical_axis", "GAIT_JOINTS", "DATASET_CITATION",
           "DATASET_LICENCE"]
