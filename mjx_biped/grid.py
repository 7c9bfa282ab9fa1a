"""Linear interpolation of samples on a uniform grid, jittable and without a search.

``jnp.interp`` finds the interval of each query by a binary search, which XLA runs as a loop (11 steps for
1 024 samples, each a few GPU kernels); on a uniform grid ``x0 + dx * i`` the interval is ``floor((x - x0) /
dx)``. Used before every physics step (the noisy-plane contact) and every control step (the speed command).
"""

from __future__ import annotations

import jax.numpy as jnp


def cell(x, x0: float, dx: float, n: int):
    """Index ``k`` of the interval ``[x0 + k dx, x0 + (k + 1) dx]`` holding ``x`` (any shape), clipped to the
    first and last of the ``n - 1`` intervals of ``n`` samples."""
    return jnp.clip(jnp.floor((x - x0) / dx).astype(jnp.int32), 0, n - 2)


def interp_uniform(fp, x0: float, dx: float, x):
    """``jnp.interp(x, x0 + dx * arange(n), fp)`` for ``fp [n]`` (n >= 1): linear between samples, held
    constant beyond both ends; equal to it up to float32 round-off."""
    fp = jnp.asarray(fp)
    x = jnp.asarray(x)
    n = fp.shape[0]
    if n == 1:
        return jnp.broadcast_to(fp[0], x.shape)
    k = cell(x, x0, dx, n)
    t = jnp.clip((x - x0) / dx - k, 0.0, 1.0)
    return fp[k] + t * (fp[k + 1] - fp[k])
