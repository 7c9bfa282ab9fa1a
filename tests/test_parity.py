"""The PyBullet twin against MuJoCo C: kinematics, dynamics, contact-free swings, standing and falling.

Tolerances and why (docs/parity.md has the measured numbers):
  * kinematics, mass matrix, bias forces: both are float64 evaluations of the same rigid-body model, so the
    issue's 1e-6 (m, relative) is a loose bound (measured: 1.6e-7 m on link frames, ~1e-16 relative).
  * contact-free swings, 0.5 s, 1e-3 rad: both integrate the same equations with semi-implicit Euler at
    1 ms (measured ~1e-15 rad) as long as no joint limit is touched (checked; the limit models differ).
  * contact (standing, falling): the contact models differ (MuJoCo: soft convex contacts that penetrate;
    Bullet: rigid LCP contacts with position-error correction), so tolerances are a margin over the
    measured gap, each stated beside its assertion.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

pytest.importorskip("pybullet")

from mjx_biped import model as model_lib  # noqa: E402
from mjx_biped.parity import compare, scenarios  # noqa: E402
from mjx_biped.parity.bullet import BulletBiped  # noqa: E402
from mjx_biped.parity.mujoco_twin import MujocoBiped  # noqa: E402
from mjx_biped.parity.run import termination_index, truncate  # noqa: E402
from mjx_biped.parity.urdf import urdf_from_model  # noqa: E402


@pytest.fixture(scope="module", params=model_lib.TORSO_ACTUATIONS)
def pair(request):
    m = model_lib.load_model(request.param)
    b = BulletBiped(request.param, mj_model=m)
    yield request.param, m, b
    b.close()


def _random_states(m, n, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = m.jnt_range[2:, 0], m.jnt_range[2:, 1]
    for _ in range(n):
        q = np.concatenate([rng.uniform(-2, 2, 1), rng.uniform(0.5, 2, 1), rng.uniform(lo, hi)])
        yield q, rng.normal(0, 2, m.nv)


def test_urdf_carries_the_bip7_numbers():
    """Parsed back from the URDF text and checked against FACTS.md's SIMBICON Bip7 values (independent of
    the MJCF): masses, link lengths, foot friction; one URDF joint per MuJoCo dof, in dof order."""
    m = model_lib.load_model("world")
    u = urdf_from_model(m)
    root = ET.fromstring(u.text)
    mass = {l.get("name"): float(l.find("inertial/mass").get("value")) for l in root.findall("link")
            if l.find("inertial") is not None}
    assert mass["torso"] == 70.0 and mass["right_thigh"] == mass["left_thigh"] == 5.0
    assert mass["right_shank"] == 4.0 and mass["right_foot"] == 1.0 and sum(mass.values()) == 90.0
    joints = {j.get("name"): j for j in root.findall("joint")}
    assert [j.name for j in u.joints] == ["root_x", "root_z", *model_lib.JOINT_NAMES]
    assert [joints[n].get("type") for n in ("root_x", "root_z", "torso")] == ["prismatic", "prismatic", "revolute"]
    z_of = lambda n: float(joints[n].find("origin").get("xyz").split()[2])
    assert z_of("right_knee") == -0.45 and z_of("right_ankle") == -0.45 and z_of("right_hip") == -0.24
    assert [float(x) for x in (joints["right_knee"].find("limit").get(k) for k in ("lower", "upper"))] == [-1.57, 0.1]
    assert u.link_friction == {"right_foot": 0.65, "left_foot": 0.65}
    spheres = root.findall("link[@name='right_foot']/collision")
    assert len(spheres) == 4 and all(float(c.find("geometry/sphere").get("radius")) == 0.01 for c in spheres)


def test_forward_kinematics_random_poses(pair):
    mode, m, b = pair
    d = mujoco.MjData(m)
    worst = 0.0
    for q, _ in _random_states(m, 20):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        for body, (frame, com) in b.body_positions(q).items():
            i = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
            worst = max(worst, np.abs(d.xpos[i] - frame).max(), np.abs(d.xipos[i] - com).max())
    assert worst < 1e-6, f"body positions differ by {worst:.2e} m"


def test_mass_matrix_and_bias_forces(pair):
    mode, m, b = pair
    d = mujoco.MjData(m)
    M = np.zeros((m.nv, m.nv))
    for q, v in _random_states(m, 20, seed=1):
        d.qpos[:], d.qvel[:] = q, v
        mujoco.mj_forward(m, d)
        mujoco.mj_fullM(m, d, M)
        Mb, bias_b = b.mass_matrix(q), b.bias_forces(q, v)
        assert np.abs(Mb - M).max() <= 1e-6 * np.abs(M).max()
        assert np.abs(bias_b - d.qfrc_bias).max() <= 1e-6 * np.abs(d.qfrc_bias).max()


@pytest.mark.parametrize("make", [scenarios.swing_fixed_root, lambda: scenarios.swing_free("world"),
                                  lambda: scenarios.swing_free("none")], ids=["fixed_root", "free_world", "free_none"])
def test_no_contact_swing_from_random_torques(make):
    s = make()
    a = compare.run_open_loop(MujocoBiped(s.torso_actuation, mj_model=s.mj_model), s.qpos0, s.qvel0, s.torques_nm, "mujoco")
    with BulletBiped(s.torso_actuation, mj_model=s.mj_model) as bb:
        b = compare.run_open_loop(bb, s.qpos0, s.qvel0, s.torques_nm, "bullet")
    assert a.time_s[-1] == pytest.approx(0.5)
    assert not a.foot_force_n.any() and not b.foot_force_n.any()
    assert scenarios.joint_limit_clearance_rad(s.mj_model, a.qpos) >= scenarios.LIMIT_MARGIN_RAD
    assert np.abs(a.qpos - s.qpos0).max() > 0.2, "the swing should move the joints by tenths of a radian"
    div = compare.divergence(s.mj_model, a, b)
    assert div["joints_max_rad"].max() < 1e-3
    for k in ("x_m", "height_m", "pitch_rad"):
        if k in div:
            assert div[k].max() < 1e-6


@pytest.fixture(scope="module", params=model_lib.TORSO_ACTUATIONS)
def stand(request):
    s = scenarios.stand_pd(request.param)
    n = int(round(s.duration_s / s.mj_model.opt.timestep))
    a = compare.run_closed_loop(MujocoBiped(s.torso_actuation, mj_model=s.mj_model), s.qpos0, s.qvel0, s.controller, n, "mujoco")
    with BulletBiped(s.torso_actuation, mj_model=s.mj_model) as bb:
        b = compare.run_closed_loop(bb, s.qpos0, s.qvel0, s.controller, n, "bullet")
    return s, a, b


def test_standing_under_pd_hold(stand):
    s, a, b = stand
    div = compare.divergence(s.mj_model, a, b)
    # Both land (2 cm drop) and stand for the whole 2 s.
    for tr in (a, b):
        assert tr.qpos[-1, model_lib.ROOT_Z] > 1.17 and np.all(tr.foot_force_n[-500:] > 300.0)
        assert tr.foot_force_n[-1].sum() == pytest.approx(9.81 * model_lib.TOTAL_MASS_KG, rel=0.02)
    # Measured ranges below are over foot-floor contact solref time constants 0.0125 - 0.02 s
    # (``python -m mjx_biped.parity --solref-sweep``; the MJCF's foot solref is being tuned); the tolerances
    # cover the whole range.
    # Landing: MuJoCo's soft contacts let the torso sink below Bullet for ~0.1 s (2.8 - 4.5 mm).
    assert div["height_m"].max() < 6e-3
    # Settled: the height gap is MuJoCo's static penetration under 90 kg (0.13 - 0.33 mm; Bullet sinks
    # 0.01 mm).
    final_gap = a.qpos[-1, model_lib.ROOT_Z] - b.qpos[-1, model_lib.ROOT_Z]
    assert -1e-3 < final_gap < 0.0
    # Pitch / forward position: the soft landing excites the robot's slow sway mode (period ~3 s, lightly
    # damped) in MuJoCo; Bullet's rigid, symmetric impact does not (pitch stays < 1e-6 rad). Over 2 s:
    # 4.2e-3 - 9.1e-3 rad / 3.9 - 8.4 mm without torso actuator, 0.85e-3 - 1.7e-3 rad / 1.2 - 2.5 mm with it.
    assert div["pitch_rad"].max() < 0.02 and div["x_m"].max() < 0.02
    assert np.abs(b.qpos[:, model_lib.QPOS_JOINTS.start]).max() < 1e-5
    # Contact timing: touchdown of both feet within 2 ms, then both agree the feet stay loaded.
    ct = compare.contact_timing(a, b)
    assert ct["events_ref"] == ct["events_other"] == 2 and ct["max_abs_offset_s"] <= 2e-3


def test_falling_over():
    s = scenarios.fall_forward("none")
    n = int(round(s.duration_s / s.mj_model.opt.timestep))
    a = compare.run_closed_loop(MujocoBiped(s.torso_actuation, mj_model=s.mj_model), s.qpos0, s.qvel0, s.controller, n, "mujoco")
    with BulletBiped(s.torso_actuation, mj_model=s.mj_model) as bb:
        b = compare.run_closed_loop(bb, s.qpos0, s.qvel0, s.controller, n, "bullet")
    k = termination_index([a, b])
    ends = [termination_index([t]) for t in (a, b)]
    # The robot tips over its toes and reaches the termination (height 0.8 m or |pitch| 0.98 rad) in both,
    # measured 0.863 - 0.866 s (MuJoCo) vs 0.871 s (Bullet); 20 ms allowed.
    assert all(e < n for e in ends) and abs(ends[0] - ends[1]) * s.mj_model.opt.timestep < 0.02
    div = compare.divergence(s.mj_model, truncate(a, k), truncate(b, k))
    # Until then: torso height within 2 cm, pitch within 0.03 rad, x within 1 cm, legs within 0.03 rad
    # (measured 1.07 - 1.44 cm, 0.012 - 0.016 rad, 1.9 - 2.5 mm, 0.014 - 0.019 rad, the largest at the end of
    # the fall, after MuJoCo's toes start to bounce at ~0.63 s while Bullet's stay in contact).
    assert div["height_m"].max() < 0.02 and div["pitch_rad"].max() < 0.03
    assert div["x_m"].max() < 0.01 and div["joints_max_rad"].max() < 0.03
    # Before the bouncing (first 0.6 s) the gap is a few mm / mrad (1.1 - 1.7 mm / 2.6e-3 - 3.6e-3 rad).
    j = int(0.6 / s.mj_model.opt.timestep)
    assert div["height_m"][:j].max() < 3e-3 and div["pitch_rad"][:j].max() < 6e-3


def test_torque_interface_errors():
    with BulletBiped("none") as b:
        with pytest.raises(ValueError, match="expected \\(6,\\)"):
            b.step(np.zeros(7))
        with pytest.raises(ValueError, match="qpos / qvel shapes"):
            b.set_state(np.zeros(8))


def test_contact_events_on_a_known_signal():
    t = np.arange(1, 11) * 0.001
    f = np.zeros((10, 2))
    f[3:7, 0] = 50.0       # right foot loaded from t = 4 ms to 7 ms
    f[5:, 1] = 11.0        # left from 6 ms
    ev = compare.contact_events(f, t)
    assert ev == [{"foot": "right", "kind": "touchdown", "time_s": 0.004},
                  {"foot": "right", "kind": "liftoff", "time_s": 0.008},
                  {"foot": "left", "kind": "touchdown", "time_s": 0.006}]
    f0 = f.copy()
    f0[0, 1] = 20.0     # loaded on the first sample: a touchdown there, then a liftoff
    assert compare.contact_events(f0, t)[2:4] == [{"foot": "left", "kind": "touchdown", "time_s": 0.001},
                                                  {"foot": "left", "kind": "liftoff", "time_s": 0.002}]
    a = compare.Trajectory("a", t, np.zeros((10, 9)), np.zeros((10, 9)), f, np.zeros((10, 7)))
    g = np.vstack([np.zeros((1, 2)), f[:-1]])      # every event 1 ms later
    b = compare.Trajectory("b", t, np.zeros((10, 9)), np.zeros((10, 9)), g, np.zeros((10, 7)))
    ct = compare.contact_timing(a, b)
    assert ct["unmatched_ref"] == 0 and [p["offset_s"] for p in ct["pairs"]] == pytest.approx([0.001] * 3)
    far = compare.contact_timing(a, b, window_s=0.0005)       # nothing within 0.5 ms: no pairs
    assert far["pairs"] == [] and far["unmatched_ref"] == far["unmatched_other"] == 3


def _stand_pose_drop(m, lift_m, ramp_rad, offset_m=0.0):
    """The stand pose raised by ``lift_m`` (zero joint angles) and the free-fall time (s) until its lowest
    foot sphere touches the plane ``z = offset_m + x tan(ramp_rad)``."""
    q0 = np.zeros(m.nq)
    q0[model_lib.ROOT_Z] = 1.18 + lift_m
    d = mujoco.MjData(m)
    d.qpos[:] = q0
    mujoco.mj_kinematics(m, d)
    sph = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for side in model_lib.FOOT_CONTACT_GEOMS for g in side]
    c = d.geom_xpos[sph]
    drop = np.min(c[:, 2] - offset_m - c[:, 0] * np.tan(ramp_rad)
                  - model_lib.CONTACT_SPHERE_RADIUS_M / np.cos(ramp_rad))
    return q0, np.sqrt(2 * drop / 9.81)


@pytest.mark.parametrize("ramp_deg", [-5.0, 5.0])
def test_ramp_ground_matches_the_tilted_floor(ramp_deg):
    """Dropped in the stand pose without torques onto a ramp, the first foot touches down when free fall
    says it should: the lowest sphere over the plane z = x tan(ramp) (toes uphill, heels downhill), in
    both simulators (first step with a nonzero foot force, within 2 ms: the 1 ms step plus semi-implicit Euler
    falling g dt^2 n (n + 1) / 2 rather than g t^2 / 2)."""
    ramp = np.deg2rad(ramp_deg)
    m = model_lib.load_model("world")
    q0, t_expected = _stand_pose_drop(m, 0.05, ramp)
    taus = np.zeros((200, m.nu))
    a = compare.run_open_loop(MujocoBiped("world", ramp_rad=ramp, mj_model=m), q0, np.zeros(m.nv), taus, "mujoco")
    with BulletBiped("world", ramp_rad=ramp, mj_model=m) as bb:
        b = compare.run_open_loop(bb, q0, np.zeros(m.nv), taus, "bullet")
    for tr in (a, b):
        t_touch = tr.time_s[np.flatnonzero(tr.foot_force_n.sum(1) > 0.0)[0]]
        assert abs(t_touch - t_expected) <= 2e-3, (tr.sim, t_touch, t_expected)
    assert m.geom_quat[model_lib.ModelIndex.of(m).floor_geom].tolist() == [1.0, 0.0, 0.0, 0.0]  # caller's model untouched


def test_mjx_matches_mujoco_c_without_contact():
    """MJX (float32) vs MuJoCo C on the free swing: float32 round-off only (measured 1.1e-6 rad)."""
    from mjx_biped.parity.mujoco_twin import mjx_rollout
    s = scenarios.swing_free("world")
    a = compare.run_open_loop(MujocoBiped("world", mj_model=s.mj_model), s.qpos0, s.qvel0, s.torques_nm, "mujoco")
    q, v, f = mjx_rollout(s.mj_model, s.qpos0, s.qvel0, s.torques_nm)
    mjx_tr = compare.Trajectory("mjx", a.time_s, q, v, f, s.torques_nm)
    assert compare.divergence(s.mj_model, a, mjx_tr)["joints_max_rad"].max() < 1e-4


def test_env_mirror_reproduces_the_environment_step():
    """EnvMirror on MuJoCo C vs the MJX environment itself, same scripted policy, 20 control steps (0.2 s) from
    the same reset: the observations (the env's own builder on the twin's state) agree to float32 / solver
    round-off (measured ~1e-6 over the run at 1.2 m/s; 1e-3 allowed, a wrong ordering or scaling of any
    component would be >= 1e-2)."""
    import jax

    from mjx_biped.env import BipedEnv
    from mjx_biped.parity import envloop

    env = BipedEnv(torso_actuation="world", reward_preset="authors")
    st = jax.jit(env.reset)(jax.random.PRNGKey(0), speed_mps=1.2, ramp_rad=0.0, phase=0.0)
    pol = envloop.ReferencePD(env)
    a = envloop.run_twin_episode(env, MujocoBiped("world"), st, pol, 20, "mujoco")
    b = envloop.run_mjx_episode(env, st, pol, 20)
    assert a.obs.shape == b.obs.shape == (20, 55)
    assert np.abs(a.obs - b.obs).max() < 1e-3
    assert np.abs(a.traj.qpos - b.traj.qpos).max() < 1e-3
    np.testing.assert_allclose(a.phase, b.phase, atol=1e-6)          # the reference's clock, step by step
    assert a.phase.shape == (20,) and np.all(np.diff(a.phase) > 0)
    # goal_m: stop right after the first step whose distance from the reset reaches it
    travelled = a.traj.qpos[:, 0] - float(st.pipeline_state.qpos[0])
    k = int(np.argmax(np.abs(travelled) > 0))
    goal = float(travelled[k:].max())
    first = int(np.argmax(travelled >= goal))
    assert first < 15                                                # (measured: step 2) - an early stop to see
    c = envloop.run_twin_episode(env, MujocoBiped("world"), st, pol, 20, "mujoco", goal_m=goal)
    assert c.traj.qpos.shape[0] == first + 1


def test_noisy_height_field_is_the_profile_polyline():
    """PyBullet's height field for a noisy plane lies where ``terrain.ground_height`` says: vertical rays at
    random x hit the profile's linear interpolation (float64 in both: 1e-6 m allowed, measured ~1e-8), and a
    wrong x origin (one sample = 5 cm along a 7 cm-amplitude profile) or height centring would be cm off."""
    from mjx_biped import terrain as terrain_lib
    prof = terrain_lib.noisy_plane_profile(0, 0.5, 0.07)
    xs = np.random.default_rng(0).uniform(terrain_lib.X_START_M + 0.01, 40.0, 100)
    with BulletBiped("world", ground_profile_m=prof) as b:
        z = np.array([b.ground_height(x) for x in xs])
    assert np.abs(z - np.interp(xs, terrain_lib.GRID_X_M, prof)).max() < 1e-6
    with pytest.raises(ValueError, match="ground_profile_m has shape"):
        BulletBiped("world", ground_profile_m=prof[:10])
    with pytest.raises(ValueError, match="must be 0"):
        BulletBiped("world", ramp_rad=0.1, ground_profile_m=prof)


def test_height_field_contact_where_free_fall_says():
    """The robot dropped without torques onto a height field that is a raised 5 deg slope (the profile
    0.03 m + x tan 5 deg) touches down when free fall onto that plane says, within 2 ms as on the ramp
    above: the contact surface, not only the ray-cast one, is where the profile puts it."""
    from mjx_biped import terrain as terrain_lib
    ramp = np.deg2rad(5.0)
    prof = 0.03 + terrain_lib.GRID_X_M * np.tan(ramp)
    m = model_lib.load_model("world")
    q0, t_expected = _stand_pose_drop(m, 0.10, ramp, offset_m=0.03)
    with BulletBiped("world", mj_model=m, ground_profile_m=prof) as bb:
        tr = compare.run_open_loop(bb, q0, np.zeros(m.nv), np.zeros((250, m.nu)), "bullet")
    t_touch = tr.time_s[np.flatnonzero(tr.foot_force_n.sum(1) > 0.0)[0]]
    assert abs(t_touch - t_expected) <= 2e-3


def test_noisy_transfer_scores_like_the_evaluation():
    """One episode's noisy-plane scores by hand: 10 m before any fall succeeds (range capped at 10 m); a
    fall at 3 m scores range 3 m; reaching 10 m on the step that terminates is not a success."""
    from types import SimpleNamespace

    from mjx_biped.parity import transfer

    def ep(x, term_step):
        qpos = np.zeros((len(x), 9))
        qpos[:, 0] = x
        return SimpleNamespace(traj=SimpleNamespace(qpos=qpos), terminated_step=term_step)
    st = SimpleNamespace(pipeline_state=SimpleNamespace(qpos=np.zeros(9) + 0.5))
    n, dt = 2000, 0.01
    walk = transfer._noisy_result(ep(0.5 + 0.1 * np.arange(1, 106), None), st, n, dt)
    assert walk["success"] and walk["range_m"] == 10.0 and walk["episode_s"] == pytest.approx(1.05)
    fall = transfer._noisy_result(ep(0.5 + 0.1 * np.arange(1, 31), 29), st, n, dt)
    assert not fall["success"] and fall["range_m"] == pytest.approx(3.0)
    late = transfer._noisy_result(ep(0.5 + 0.1 * np.arange(1, 101), 99), st, n, dt)
    assert not late["success"] and late["range_m"] == pytest.approx(10.0)


@pytest.mark.parametrize("internal_edge", [True, False])
def test_flat_height_field_contact_normals(internal_edge):
    """The robot sliding forward at 1 m/s without torques over a flat height field (0.2 s): with Bullet's
    internal-edge correction (the default) every contact normal is vertical, as on the plane; without it
    spheres crossing the edges between coplanar triangles get tilted edge normals (measured down to
    n_z = 0.82), the artefact the correction is there for."""
    from mjx_biped import terrain as terrain_lib
    m = model_lib.load_model("world")
    q0 = np.zeros(m.nq)
    q0[model_lib.ROOT_Z] = 1.18 + 0.002
    v0 = np.zeros(m.nv)
    v0[model_lib.ROOT_X] = 1.0
    with BulletBiped("world", mj_model=m, ground_profile_m=np.zeros(terrain_lib.N_SAMPLES),
                     hfield_internal_edge=internal_edge) as b:
        b.set_state(q0, v0)
        nz = []
        for _ in range(200):
            b.step(np.zeros(m.nu))
            nz += [c[7][2] for c in b.p.getContactPoints(bodyA=b.robot, bodyB=b.ground)]
    assert len(nz) > 500
    assert (min(nz) > 1 - 1e-6) if internal_edge else (min(nz) < 0.95)


def test_imitation_transfer_trace_starts_at_the_reset_and_holds_after_a_fall():
    """``transfer._padded_trace``: index 0 is the reset state (joints and phase), steps 1..k the episode's,
    then the last values held, and terminated from the fall step's own index on (as the evaluation's traces), so
    ``imitation.summarise`` analyses exactly the steps the episode ran before falling."""
    from types import SimpleNamespace

    from mjx_biped.parity import transfer

    k, n = 5, 8
    qpos = np.arange(k * 9, dtype=float).reshape(k, 9)
    ep = SimpleNamespace(traj=SimpleNamespace(qpos=qpos), phase=0.1 * np.arange(1, k + 1), terminated_step=k - 1)
    st = SimpleNamespace(pipeline_state=SimpleNamespace(qpos=-np.ones(9)), info={"phase": 0.05})
    q, ph, term = transfer._padded_trace(ep, st, n)
    assert q.shape == (n + 1, 7) and ph.shape == term.shape == (n + 1,)
    assert (q[0] == -1).all() and ph[0] == 0.05
    np.testing.assert_array_equal(q[1:k + 1], qpos[:, 2:9])
    np.testing.assert_array_equal(q[k + 1:], np.broadcast_to(qpos[-1, 2:9], (n - k, 7)))
    assert ph[-1] == pytest.approx(0.5)
    np.testing.assert_array_equal(term, np.arange(n + 1) >= k)
