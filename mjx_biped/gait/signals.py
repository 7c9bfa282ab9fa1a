"""Signal processing of marker trajectories: gap filling (:func:`fill_gaps`), zero-phase low-pass
(:func:`lowpass`) and linear interpolation at given times (:func:`interp_at`).

Conventions: samples run along axis 0 of ``[frames, ...]`` arrays at a constant rate, sample ``i`` at time
``t0 + i / rate``; a missing sample is NaN, and every column is treated on its own. Interior gaps are filled
by a cubic spline through the column's valid samples. The low-pass is a Butterworth filter as second-order
sections run forward and backward (``scipy.signal.butter(..., output="sos")`` + ``sosfiltfilt``: the same
filter as ``butter`` + ``filtfilt``, numerically safer at low cut-off / rate ratios), on each contiguous
valid stretch.
"""

from __future__ import annotations

import numpy as np
from scipy import signal
from scipy.interpolate import CubicSpline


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


__all__ = ["fill_gaps", "lowpass", "interp_at"]
