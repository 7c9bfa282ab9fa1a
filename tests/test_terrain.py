"""Terrains: noisy-plane generator, ground_height, and the height field / ramp seen by MuJoCo C (mj_ray)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_biped import model as M
from mjx_biped import terrain as T


def test_profile_reproducible_from_seed_and_distinct():
    a = T.noisy_plane_profile(0, 0.5, 0.1)
    np.testing.assert_array_equal(a, T.noisy_plane_profile(0, 0.5, 0.1))
    assert np.abs(a - T.noisy_plane_profile(1, 0.5, 0.1)).max() > 0.05   # NP0 != NP1
    assert np.abs(a - T.noisy_plane_profile(0, 1.0, 0.1)).max() > 0.05   # resolutions differ
    table, keys = T.noisy_plane_table()
    assert table.shape == (8, T.N_SAMPLES) and keys[T.terrain_id("NP1", 2.0)] == ("NP1", 2.0)
    np.testing.assert_array_equal(table[T.terrain_id("NP0", 0.5)], T.noisy_plane_profile(0, 0.5, 1.0))


def test_profile_scales_with_amplitude_and_has_flat_start():
    unit = T.noisy_plane_profile(1, 0.25, 1.0)
    for amp in (0.01, 0.07, 0.2):
        np.testing.assert_allclose(T.noisy_plane_profile(1, 0.25, amp), amp * unit, rtol=1e-12, atol=0)
    assert np.all(unit[T.GRID_X_M <= T.FLAT_UNTIL_M] == 0.0)
    assert np.abs(unit[T.GRID_X_M > T.FLAT_UNTIL_M + 1.0]).max() > 0.5
    assert T.GRID_X_M[1] - T.GRID_X_M[0] == pytest.approx(0.05) and len(T.GRID_X_M) == 1024


@pytest.mark.parametrize("res", T.RESOLUTIONS_M)
def test_random_walk_steps_bounded_by_amplitude(res):
    """At the knots the spline passes through the random walk, whose steps are clipped to +-amplitude."""
    amp = 0.1
    h = T.noisy_plane_profile(0, res, amp)
    knots = np.arange(T.FLAT_UNTIL_M, T.GRID_X_M[-1], res)
    hk = np.interp(knots, T.GRID_X_M, h)
    steps = np.diff(hk)
    assert np.abs(steps).max() <= amp + 1e-9
    assert np.abs(steps).max() > 0.5 * amp


def test_bad_terrain_arguments():
    with pytest.raises(ValueError, match="resolution_m"):
        T.noisy_plane_profile(0, 0.01)
    with pytest.raises(ValueError, match="amplitude_m"):
        T.noisy_plane_profile(0, 0.5, -0.1)
    with pytest.raises(ValueError, match="realisation"):
        T.terrain_id("NP7", 0.5)
    with pytest.raises(ValueError, match=r"\[-15.0, 15.0\] deg"):
        T.check_ramp_deg(20.0)


def test_ground_height_ramp_and_profile():
    x = jnp.linspace(-2.0, 10.0, 7)
    np.testing.assert_allclose(T.ground_height(x, np.deg2rad(10.0)), np.tan(np.deg2rad(10.0)) * np.asarray(x),
                               rtol=1e-6)
    prof = jnp.asarray(T.noisy_plane_profile(0, 1.0, 0.05), jnp.float32)
    gh = jax.jit(lambda x: T.ground_height(x, 0.0, prof))
    np.testing.assert_allclose(gh(jnp.asarray(T.GRID_X_M[100:110], jnp.float32)), prof[100:110], atol=1e-6)
    mid = 0.5 * (T.GRID_X_M[300] + T.GRID_X_M[301])
    assert float(gh(jnp.float32(mid))) == pytest.approx(0.5 * float(prof[300] + prof[301]), abs=1e-6)
    # floor_quat's plane normal is (-sin, 0, cos): the points x, ground_height(x) lie on the plane
    r = 0.2
    q = np.asarray(T.floor_quat(r), float)
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, q)
    n = mat.reshape(3, 3)[:, 2]
    np.testing.assert_allclose(n, [-np.sin(r), 0, np.cos(r)], atol=1e-7)
    assert abs(n @ [3.0, 0.0, float(T.ground_height(3.0, r))]) < 1e-6


def _ray_down(m, d, x):
    geomid = np.zeros(1, np.int32)
    dist = mujoco.mj_ray(m, d, np.array([x, 0.0, 5.0]), np.array([0.0, 0.0, -1.0]), None, 1, -1, geomid)
    return 5.0 - dist


def test_mujoco_c_surface_matches_ground_height():
    """An independent check: MuJoCo C's own ray cast onto the compiled ramp and height field."""
    xs = np.linspace(-3.0, 20.0, 37)
    r = np.deg2rad(-12.0)
    m = M.load_model("none", ramp_rad=r)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose([_ray_down(m, d, x) for x in xs], T.ground_height(xs, r), atol=1e-6)
    mh = M.load_model("none", T.HFIELD)
    prof = T.noisy_plane_profile(1, 0.5, 0.15)
    M.set_hfield_heights(mh, prof)
    dh = mujoco.MjData(mh)
    mujoco.mj_forward(mh, dh)
    np.testing.assert_allclose([_ray_down(mh, dh, x) for x in xs], T.ground_height(xs, 0.0, prof), atol=1e-5)


def test_height_field_offset_covers_every_shipped_profile():
    table, _ = T.noisy_plane_table()
    assert np.abs(table).max() * T.AMPLITUDE_RANGE_M[1] < T.HFIELD.offset_m
