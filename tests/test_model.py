"""The biped MJCF against SIMBICON's numbers, the sign conventions, and MJX against MuJoCo C."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from mjx_biped import model as M
from mjx_biped import terrain as T


@pytest.fixture(scope="module")
def m():
    return M.load_model("world")


def _body(m, name):
    return mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)


def _kin(m, q7, root=(0.0, 0.0)):
    d = mujoco.MjData(m)
    d.qpos[:] = np.concatenate([root, q7])
    mujoco.mj_kinematics(m, d)
    return d


def test_masses_and_inertias(m):
    assert m.body_mass.sum() == pytest.approx(90.0)
    expect = {"torso": (70, 1.475), "right_thigh": (5, 0.0885), "right_shank": (4, 0.0696), "right_foot": (1, 0.01),
              "left_thigh": (5, 0.0885), "left_shank": (4, 0.0696), "left_foot": (1, 0.01)}
    for name, (mass, iyy) in expect.items():
        b = _body(m, name)
        assert m.body_mass[b] == pytest.approx(mass)
        assert m.body_inertia[b][1] == pytest.approx(iyy)  # pitch axis (principal frame = body frame here)
        np.testing.assert_allclose(m.body_iquat[b], [1, 0, 0, 0], atol=1e-12)


def test_leg_length_and_centres_of_mass(m):
    d = _kin(m, np.zeros(7))
    torso, foot = _body(m, "torso"), _body(m, "right_foot")
    hip = d.xpos[_body(m, "right_thigh")]
    knee = d.xpos[_body(m, "right_shank")]
    ankle = d.xpos[foot]
    sph = M.ModelIndex.of(m).foot_geoms[0]
    sole_z = d.geom_xpos[sph, 2].min() - M.CONTACT_SPHERE_RADIUS_M
    assert hip[2] - sole_z == pytest.approx(0.94, abs=1e-9)
    assert hip[2] - knee[2] == pytest.approx(0.45) and knee[2] - ankle[2] == pytest.approx(0.45)
    # torso CoM 0.24 m above the hip; thigh / shank CoM at mid-length; foot CoM (0.04, -0.02) from the ankle
    assert d.xipos[torso][2] - hip[2] == pytest.approx(0.24)
    assert d.xipos[torso][0] == pytest.approx(hip[0])
    assert d.xipos[_body(m, "right_thigh")][2] == pytest.approx(hip[2] - 0.225)
    assert d.xipos[_body(m, "right_shank")][2] == pytest.approx(knee[2] - 0.225)
    np.testing.assert_allclose(d.xipos[foot][[0, 2]] - ankle[[0, 2]], [0.04, -0.02], atol=1e-12)
    # SIMBICON contact points heel (-0.04, -0.04) and toe (0.12, -0.04) from the ankle (lowest sphere points)
    pts = d.geom_xpos[sph][:, [0, 2]] - ankle[[0, 2]] - [0.0, M.CONTACT_SPHERE_RADIUS_M]
    np.testing.assert_allclose(sorted(map(tuple, pts.round(9))), [(-0.04, -0.04)] * 2 + [(0.12, -0.04)] * 2, atol=1e-9)
    assert M.LEG_LENGTH_M == pytest.approx(0.94) and M.STANDING_TORSO_HEIGHT_M == pytest.approx(1.18)


def test_joints_order_axes_and_limits(m):
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(m.njnt)]
    assert names == ["root_x", "root_z", *M.JOINT_NAMES]
    for j in range(2, 9):
        np.testing.assert_allclose(m.jnt_axis[j], [0, -1, 0])
    lim = dict(zip(M.JOINT_NAMES, m.jnt_range[2:]))
    np.testing.assert_allclose(lim["torso"], [-1.01, 1.01])
    for side in ("right", "left"):
        np.testing.assert_allclose(lim[f"{side}_hip"], [-1.57, 1.57])
        np.testing.assert_allclose(lim[f"{side}_knee"], [-1.57, 0.1])
        np.testing.assert_allclose(lim[f"{side}_ankle"], [-1.57, 0.5])
    assert m.opt.timestep == pytest.approx(0.001)


def test_sign_conventions(m):
    base = _kin(m, np.zeros(7))
    foot = _body(m, "right_foot")
    hip_flex = _kin(m, [0, 0.5, 0, 0, 0, 0, 0])
    assert hip_flex.xpos[foot][0] > base.xpos[foot][0] + 0.3          # hip > 0: thigh (foot) forward
    knee_flex = _kin(m, [0, 0, -0.5, 0, 0, 0, 0])
    assert knee_flex.xpos[foot][0] < -0.1                              # knee < 0: shank backwards
    dorsi = _kin(m, [0, 0, 0, 0.3, 0, 0, 0])
    toe = M.ModelIndex.of(m).foot_geoms[0, 2]
    assert dorsi.geom_xpos[toe][2] > base.geom_xpos[toe][2] + 0.02    # ankle > 0: toes up
    lean = _kin(m, [0.3, 0, 0, 0, 0, 0, 0])
    torso_top = lean.xpos[_body(m, "torso")] + lean.xmat[_body(m, "torso")].reshape(3, 3) @ [0, 0, 0.24]
    assert torso_top[0] < -0.05                                        # torso > 0: leaning back


def test_actuators_both_modes():
    mw, mn = M.load_model("world"), M.load_model("none")
    assert mw.nu == 7 and mn.nu == 6
    np.testing.assert_allclose(mw.actuator_ctrlrange[:, 1], M.MAX_TORQUE_NM)
    np.testing.assert_allclose(mn.actuator_ctrlrange[:, 1], M.MAX_TORQUE_NM[1:])
    # the world torque acts on the root pitch hinge (torso relative to the world)
    assert mw.actuator_trnid[0, 0] == mujoco.mj_name2id(mw, mujoco.mjtObj.mjOBJ_JOINT, "torso")
    assert [mn.actuator_trnid[i, 0] for i in range(6)] == list(range(3, 9))
    assert M.actuated_joints("none") == (1, 2, 3, 4, 5, 6)
    with pytest.raises(ValueError, match="torso_actuation='hip'"):
        M.load_model("hip")
    with pytest.raises(ValueError, match="ramp_rad"):
        M.load_model("world", ramp_rad=0.5)


def test_only_foot_spheres_touch_the_ground(m):
    mx = mjx.put_model(m, impl="jax")
    d = jax.jit(mjx.collision)(mx, mjx.make_data(mx))  # the contact list is static in MJX
    geom = np.asarray(d._impl.contact.geom)
    idx = M.ModelIndex.of(m)
    assert geom.shape == (8, 2)
    assert set(geom[:, 0]) == {idx.floor_geom}
    assert sorted(geom[:, 1]) == sorted(idx.foot_geoms.ravel())
    np.testing.assert_allclose(m.geom_friction[idx.foot_geoms.ravel(), 0], 0.65)
    assert m.geom_friction[idx.floor_geom, 0] == pytest.approx(0.65)


def test_hfield_variant():
    m = M.load_model("world", T.HFIELD)
    assert m.nhfield == 1 and m.geom_type[M.ModelIndex.of(m).floor_geom] == mujoco.mjtGeom.mjGEOM_HFIELD
    prof = np.linspace(0.0, 0.3, T.N_SAMPLES)
    M.set_hfield_heights(m, prof)
    np.testing.assert_allclose(m.hfield_data.reshape(2, -1) * m.hfield_size[0, 2], [prof + 5.0, prof + 5.0],
                               rtol=1e-6)
    with pytest.raises(ValueError, match="shape"):
        M.set_hfield_heights(m, prof[:-1])
    with pytest.raises(ValueError, match="outside the field's range"):
        M.set_hfield_heights(m, prof + T.HFIELD.elevation_m)


def test_sphere_plane_variant_pairs_each_sphere_with_its_own_plane():
    m = M.load_model("world", T.HFIELD, sphere_planes=True)
    idx = M.ModelIndex.of(m)
    spheres, planes = idx.foot_geoms.ravel(), idx.sphere_planes.ravel()
    assert planes.shape == (8,) and M.ModelIndex.of(M.load_model("world")).sphere_planes.size == 0
    assert m.geom_contype[idx.floor_geom] == m.geom_conaffinity[idx.floor_geom] == 0   # floor: rendering only
    for i, s_ in enumerate(spheres):
        for j, p in enumerate(planes):
            collide = (m.geom_contype[p] & m.geom_conaffinity[s_]) or (m.geom_contype[s_] & m.geom_conaffinity[p])
            assert bool(collide) == (i == j)
        assert m.geom_type[planes[i]] == mujoco.mjtGeom.mjGEOM_PLANE
    np.testing.assert_array_equal(m.geom_friction[planes], np.broadcast_to(m.geom_friction[idx.floor_geom], (8, 3)))
    np.testing.assert_array_equal(m.geom_solref[planes], np.broadcast_to(m.geom_solref[idx.floor_geom], (8, 2)))


# ---------------------------------------------------------------- MJX (JAX) against MuJoCo C
N_STEPS = 500  # 0.5 s at 1 kHz


@pytest.fixture(scope="module")
def mjx_rollout():
    @jax.jit
    def roll(mx, qpos, ctrls):
        d = mjx.make_data(mx).replace(qpos=qpos)
        def body(d, u):
            d = mjx.step(mx, d.replace(ctrl=u))
            return d, d.qpos
        return jax.lax.scan(body, d, ctrls)[1]
    return roll


def _torque_sequence():
    t = np.arange(N_STEPS) * 1e-3
    u = np.zeros((N_STEPS, 7))
    u[:, 0] = 30 * np.sin(2 * np.pi * 2 * t)
    u[:, 1], u[:, 4] = 40 * np.sin(2 * np.pi * 1.5 * t), -40 * np.sin(2 * np.pi * 1.5 * t)
    u[:, 2], u[:, 5] = 20 * np.sin(2 * np.pi * 3 * t), -20 * np.sin(2 * np.pi * 3 * t)
    u[:, 3], u[:, 6] = 10 * np.cos(2 * np.pi * t), -10 * np.cos(2 * np.pi * t)
    return u


@pytest.mark.parametrize("ramp_deg", [0.0, 10.0])
def test_mjx_matches_mujoco_c(mjx_rollout, ramp_deg):
    ramp = np.deg2rad(ramp_deg)
    mc = M.load_model("world", ramp_rad=ramp)
    q7 = np.array([0.05, 0.2, -0.3, 0.1, -0.1, -0.2, 0.1])
    d = _kin(mc, q7)
    sph = M.ModelIndex.of(mc).foot_geoms.ravel()
    low = d.geom_xpos[sph, 2] - M.CONTACT_SPHERE_RADIUS_M - np.tan(ramp) * d.geom_xpos[sph, 0]
    qpos0 = np.concatenate([[0.0, 0.005 - low.min()], q7])  # lowest foot point 5 mm above the ramp
    u = _torque_sequence()
    dc = mujoco.MjData(mc)
    dc.qpos[:] = qpos0
    qc = np.empty((N_STEPS, mc.nq))
    for i in range(N_STEPS):
        dc.ctrl[:] = u[i]
        mujoco.mj_step(mc, dc)
        qc[i] = dc.qpos
    assert dc.ncon >= 2  # the feet did land: the comparison includes contact dynamics
    # MJX: the flat model with the floor tilted through geom_quat, as the environment does it. In float64, as
    # MuJoCo C: in float32 the rounding differences grow through contact events to about 2e-3 in some 0.5 s
    # runs (1e-5 in others), which says nothing about the implementation.
    with jax.enable_x64(True):
        mx = mjx.put_model(M.load_model("world"), impl="jax")
        floor = M.ModelIndex.of(mc).floor_geom
        mx = mx.replace(geom_quat=mx.geom_quat.at[floor].set(T.floor_quat(jnp.float64(ramp))))
        qm = np.asarray(mjx_rollout(mx, jnp.asarray(qpos0, jnp.float64), jnp.asarray(u, jnp.float64)))
    assert qm.dtype == np.float64
    err = np.abs(qm - qc).max()
    print(f"MJX vs C, {ramp_deg} deg ramp: max |dqpos| = {err:.2e}")
    assert err < 1e-3, f"max |qpos_mjx - qpos_c| = {err:.2e} over 0.5 s on a {ramp_deg} deg ramp"
