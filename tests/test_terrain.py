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
    assert np.abs(table).max() * T.AMPLITUDE_RANGE_M[1] < min(T.HFIELD.offset_m, T.HFIELD.elevation_m - T.HFIELD.offset_m)


def _polyline_distance(prof, qx, qz):
    """Brute force in float64: signed distance from (qx, qz) to every segment of the polyline, continued by
    long flat segments beyond its ends."""
    xs = np.concatenate([[T.GRID_X_M[0] - 100.0], T.GRID_X_M, [T.GRID_X_M[-1] + 100.0]])
    hs = np.concatenate([[prof[0]], prof, [prof[-1]]])
    ax, az, ex, ez = xs[:-1], hs[:-1], np.diff(xs), np.diff(hs)
    t = np.clip(((qx[:, None] - ax) * ex + (qz[:, None] - az) * ez) / (ex * ex + ez * ez), 0.0, 1.0)
    d = np.hypot(qx[:, None] - ax - t * ex, qz[:, None] - az - t * ez).min(axis=1)
    return np.where(qz < np.interp(qx, T.GRID_X_M, prof), -d, d)


def test_nearest_ground_point_against_brute_force():
    rng = np.random.default_rng(3)
    prof = T.noisy_plane_profile(0, 0.25, 0.20)
    qx = np.concatenate([rng.uniform(-1.0, 12.0, 300), [-6.0, -5.0, 46.5, 47.0]])
    qz = np.interp(qx, T.GRID_X_M, prof) + np.concatenate([rng.uniform(-0.03, 0.05, 300), [0.02, -0.01, 0.03, 0.0]])
    qz[-4:] = np.array([prof[0], prof[0], prof[-1], prof[-1]]) + [0.02, -0.01, 0.03, 0.0]
    px, pz, nx, nz, dist = (np.asarray(a, np.float64) for a in T.nearest_ground_point(prof, qx, qz))
    np.testing.assert_allclose(np.hypot(nx, nz), 1.0, atol=1e-6)   # float32
    np.testing.assert_allclose(dist, _polyline_distance(prof, qx, qz), atol=2e-6)   # float32 against float64
    np.testing.assert_allclose(px + dist * nx, qx, atol=1e-5)                   # q = p + dist n
    np.testing.assert_allclose(pz + dist * nz, qz, atol=1e-5)
    np.testing.assert_allclose(pz, np.interp(px, T.GRID_X_M, prof), atol=1e-5)   # p lies on the ground
    np.testing.assert_allclose([nx[-1], nz[-1]], [0.0, 1.0])                      # beyond the end: flat
    # the plane with that normal through p: its quaternion turns +z onto n
    w, _, y, _ = np.asarray(T.plane_quat_for_normal(nx, nz)).T
    np.testing.assert_allclose(np.stack([2 * w * y, 1 - 2 * y * y], -1), np.stack([nx, nz], -1), atol=1e-6)
    np.testing.assert_allclose(np.asarray(T.plane_quat_for_normal(-np.sin(0.2), np.cos(0.2))),
                               np.asarray(T.floor_quat(0.2)), atol=1e-6)


@pytest.mark.parametrize("realisation,resolution_m,amplitude_m", [("NP0", 0.25, 0.20), ("NP1", 0.5, 0.05)])
def test_nearest_ground_point_is_mujoco_c_height_field_contact(realisation, resolution_m, amplitude_m):
    """Independent check of the per-sphere planes: MuJoCo C's height-field collision (prisms) of the foot
    spheres, the robot lowered until one sphere penetrates 0.5-3 mm. Every sphere that touches the
    polyline gets a C contact whose normal is within 0.1 deg of ours and whose distance equals ours."""
    m = M.load_model("world", T.HFIELD)
    prof = T.noisy_plane_profile(T.REALISATIONS[realisation], resolution_m, amplitude_m)
    M.set_hfield_heights(m, prof)
    d = mujoco.MjData(m)
    idx = M.ModelIndex.of(m)
    spheres = list(idx.foot_geoms.ravel())
    rng = np.random.default_rng(1)
    compared = 0
    for _ in range(200):
        q = np.zeros(m.nq)
        q[0], q[1], q[2:] = rng.uniform(1.5, 9.0), 3.0, rng.uniform(-0.3, 0.3, 7)
        for drop in (True, False):
            d.qpos[:] = q
            mujoco.mj_kinematics(m, d)
            xyz = d.geom_xpos[spheres]
            px, pz, nx, nz, dist = (np.asarray(a) for a in T.nearest_ground_point(prof, xyz[:, 0], xyz[:, 2]))
            pen = dist - M.CONTACT_SPHERE_RADIUS_M
            if drop:
                q[1] -= pen.min() + rng.uniform(0.0005, 0.003)
        mujoco.mj_collision(m, d)
        for i in np.flatnonzero(pen < 0):
            cons = [c for c in d.contact[:d.ncon] if spheres[i] in c.geom]
            assert cons, f"MuJoCo C finds no contact for sphere {i} at depth {pen[i]:.4f} m"
            normals = np.array([c.frame[:3] for c in cons])
            normals *= np.sign(normals[:, 2:3] + 1e-12)
            j = int(np.argmax(normals @ [nx[i], 0.0, nz[i]]))
            angle = np.degrees(np.arccos(min(1.0, normals[j] @ [nx[i], 0.0, nz[i]])))
            assert angle < 0.1
            assert abs(cons[j].dist - pen[i]) < 1e-5
            compared += 1
    assert compared > 20
