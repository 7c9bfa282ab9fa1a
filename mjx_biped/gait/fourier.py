"""The frequency-domain cycle representation and its analytic evaluation at any phase.

A cycle ``q[j, joint]`` sampled at phases ``j / N`` (``N = 32``) is represented by its real FFT
``X[joint, k] = sum_j q[j] exp(-2 pi i k j / N)``, ``k = 0..N/2`` (17 bins). The real feature vector the
generator predicts holds, per joint, the real parts of the 17 bins, then their imaginary parts
(6 x 2 x 17 = 204 values, as the authors' network output).

The continuous reference is the trigonometric interpolant of the samples,

    q(phase) = (1/N) [Re X_0 + 2 sum_{k=1}^{N/2-1} (Re X_k cos(2 pi k phase) - Im X_k sin(2 pi k phase))
                      + Re X_{N/2} cos(pi N phase)],

which equals ``irfft(X)`` at every sample phase, is periodic with period 1, and has the analytic derivative
used for reference velocities (no finite differences).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from mjx_biped.gait.cycles import N_JOINTS, N_SAMPLES

N_BINS = N_SAMPLES // 2 + 1
N_FEATURES = N_JOINTS * 2 * N_BINS


def encode(cycles) -> np.ndarray:
    """``[..., 32, 6]`` angle samples -> complex coefficients ``[..., 6, 17]`` (numpy)."""
    cycles = np.asarray(cycles)
    if cycles.shape[-2:] != (N_SAMPLES, N_JOINTS):
        raise ValueError(f"cycles must be [..., {N_SAMPLES}, {N_JOINTS}], got shape {cycles.shape}")
    return np.fft.rfft(np.swapaxes(cycles, -1, -2), axis=-1)


def to_features(coeffs):
    """Complex ``[..., 6, 17]`` -> real ``[..., 204]`` (per joint: 17 real parts, then 17 imaginary)."""
    stacked = jnp.stack([jnp.real(coeffs), jnp.imag(coeffs)], axis=-2)  # [..., 6, 2, 17]
    return stacked.reshape(stacked.shape[:-3] + (N_FEATURES,))


def from_features(features):
    """Real ``[..., 204]`` -> (real, imag) parts, each ``[..., 6, 17]``."""
    features = jnp.asarray(features)
    if features.shape[-1] != N_FEATURES:
        raise ValueError(f"features must end in {N_FEATURES}, got shape {features.shape}")
    parts = features.reshape(features.shape[:-1] + (N_JOINTS, 2, N_BINS))
    return parts[..., 0, :], parts[..., 1, :]


def decode(re, im):
    """(real, imag) ``[..., 6, 17]`` -> samples ``[..., 32, 6]`` (differentiable; equals numpy's irfft)."""
    samples = jnp.fft.irfft(re + 1j * im, n=N_SAMPLES, axis=-1)
    return jnp.swapaxes(samples, -1, -2)


def evaluate(re, im, phase):
    """Angles and d(angle)/d(phase) of the interpolant at ``phase`` (cycles, any real value).

    ``re``/``im``: ``[..., 6, 17]``; ``phase`` broadcasts against the leading dims. Returns two ``[..., 6]``.
    """
    k = jnp.arange(N_BINS, dtype=re.dtype)
    weight = jnp.where((k == 0) | (k == N_SAMPLES // 2), 1.0, 2.0) / N_SAMPLES
    angle = 2.0 * jnp.pi * k * jnp.asarray(phase, dtype=re.dtype)[..., None, None]
    cos, sin = jnp.cos(angle), jnp.sin(angle)
    nyquist_or_dc = (k == 0) | (k == N_SAMPLES // 2)
    im = jnp.where(nyquist_or_dc, 0.0, im)  # the imaginary parts of these bins do not enter a real signal
    q = jnp.sum(weight * (re * cos - im * sin), axis=-1)
    dq_dphase = jnp.sum(weight * 2.0 * jnp.pi * k * (-re * sin - im * cos), axis=-1)
    return q, dq_dphase
