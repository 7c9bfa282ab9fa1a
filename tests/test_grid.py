"""Search-free interpolation on uniform grids against numpy's interp."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_biped import grid


@pytest.mark.parametrize("n, x0, dx", [(1, 0.0, 1.0), (2, 0.0, 1.0), (9, 0.0, 2.5), (1024, -5.0, 0.05)])
def test_interp_uniform_is_numpy_interp(n, x0, dx):
    rng = np.random.default_rng(n)
    fp = rng.normal(size=n)
    xp = x0 + dx * np.arange(n)
    x = np.concatenate([rng.uniform(x0 - 2 * dx - 1.0, xp[-1] + 2 * dx + 1.0, 500), xp, xp[:-1] + 0.5 * dx])
    got = np.asarray(jax.jit(lambda f, q: grid.interp_uniform(f, x0, dx, q))(jnp.asarray(fp, jnp.float32),
                                                                           jnp.asarray(x, jnp.float32)))
    assert got.shape == x.shape
    # float32: |x| up to ~56 (ulp 4e-6) times slopes up to a few per unit
    np.testing.assert_allclose(got, np.interp(x, xp, fp), atol=2e-5 * max(1.0, 1.0 / dx))


def test_cell_clips_to_the_grid():
    k = np.asarray(grid.cell(jnp.array([-10.0, 0.0, 0.99, 1.0, 3.5, 99.0]), 0.0, 1.0, 5))
    np.testing.assert_array_equal(k, [0, 0, 0, 1, 3, 3])
