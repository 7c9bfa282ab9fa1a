"""C3D file reader: one motion-capture trial of the Schreiber & Moissenet (2019) dataset, as stored on disk.

Dataset layout (see ``shared/data/README.md``): ``<subject>/<subject>_C<k>_<nn>.c3d``, ISB marker labels,
an ``EVENT`` group with "Foot Strike" / "Foot Off" in the "Left" / "Right" contexts, and a ``SUBJECT``
group holding the leg lengths. :func:`read_c3d` -> :class:`C3DTrial` gives low-level access through ezc3d
(point labels, rate, frame count, marker trajectories in metres, events, parameters) and works on any C3D
file; :func:`subject_leg_lengths` reads the leg lengths. :mod:`mjx_biped.gait.segmentation` turns a trial
into gait cycles; :mod:`mjx_biped.gait.corpus` walks a folder.

What is read, and the units assumed
-----------------------------------
* Markers (labels matched case-insensitively, a ``Subject:`` prefix ignored), per side ``R_`` / ``L_``
  (``SEGMENT_MARKERS``): ``FTC`` greater trochanter, ``FLE`` lateral femoral epicondyle, ``FAL`` lateral
  malleolus, ``FCC`` calcaneus, ``FM1`` first metatarsal head; trunk markers (``DEFAULT_TRUNK_MARKERS``):
  ``SJN`` jugular notch, ``SXS`` xiphoid, ``CV7``, ``TV2``, ... ``POINT:UNITS`` gives mm / cm / m (missing:
  mm, the C3D default). A sample is missing when it is NaN (ezc3d's mark for a negative residual) or exactly
  (0, 0, 0).
* Point rate ``POINT:RATE``; time of sample ``i`` is ``(first_frame + i) / rate`` with ezc3d's 0-based
  ``header.points.first_frame`` -- the time base of ``EVENT:TIMES`` (row 0 minutes, row 1 seconds), so
  event times need no shift for cropped trials (times written relative to the first frame are detected by
  :func:`mjx_biped.gait.segmentation.event_time_shift`). Event labels / contexts match ignoring case, spaces
  and underscores.
* Leg lengths from ``SUBJECT``: the Rehazenter layout ``SUBJECT:LABELS`` / ``SUBJECT:VALUES`` (labels
  ``R_legLength`` / ``L_legLength``), else parameters named ``SUBJECT:R_LEGLENGTH`` / ``L_LEGLENGTH``, else
  Plug-in-Gait's ``PROCESSING:RLegLength`` / ``LLegLength``. Unit: a value above 10 is taken as millimetres
  (converted to m), a value below 10 as metres (whatever ``UNITS`` says: clinical exports mix them); the
  result must lie in 0.5-1.3 m, otherwise the trial is rejected.
* Frames present vs ``POINT:FRAMES``: fewer means the file is truncated (ezc3d reads the rest silently).
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np

SIDES = ("R", "L")
SEGMENT_MARKERS = ("FTC", "FLE", "FAL", "FCC", "FM1")
DEFAULT_TRUNK_MARKERS = ("SJN", "SXS", "CV7", "TV2", "TV8", "TV10", "TV12")
FOOT_STRIKE, FOOT_OFF = "Foot Strike", "Foot Off"
LEG_LENGTH_RANGE_M = (0.5, 1.3)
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


__all__ = ["C3DGaitError", "C3DEvent", "C3DTrial", "read_c3d", "subject_leg_lengths", "SIDES", "SEGMENT_MARKERS",
           "DEFAULT_TRUNK_MARKERS", "FOOT_STRIKE", "FOOT_OFF", "DATASET_CITATION", "DATASET_LICENCE"]
