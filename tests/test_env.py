"""The walking environment: config validation, observation layout, reward terms against hand computations,
terminations, RSI, per-environment ramps / height fields, jit + vmap."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from mujoco import mjx

from mjx_biped import model as M
from mjx_biped import terrain as T
from mjx_biped.env import BipedEnv, EnvConfig, OBS_LAYOUT, OBS_SIZE, OBS_SLICES
from mjx_biped.env import rewards as R
from mjx_biped import config_tree
from mjx_biped.gait import reference


GEN = reference.load_default()  # the shipped generator
N = 8


@pytest.fixture(scope="module")
def plane():
    env = BipedEnv(generator=GEN)
    return env, jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))


@pytest.fixture(scope="module")
def noisy_envs():
    """``noisy_envs(contact)``: the noisy-terrain environment with that contact model and its jitted, vmapped
    reset and step, built once for the module (the tests that step it share the compilations)."""
    built = {}

    def get(contact):
        if contact not in built:
            env = BipedEnv(generator=GEN, terrain="noisy", noisy_contact=contact)
            built[contact] = env, jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))
        return built[contact]
    return get


# ---------------------------------------------------------------- config
@pytest.mark.parametrize("overrides, match", [
    (dict(max_torque_nm=(500, -500, 300, 150, 500, 300, 150)), "max_torque_nm"),
    (dict(max_torque_nm=(500, 500, 300)), r"max_torque_nm.*7 values"),
    ({"terrain.ramp_range_deg": (-20.0, 5.0)}, r"terrain.ramp_range_deg.*\[-15.0, 15.0\]"),
    ({"terrain.ramp_range_deg": (5.0, -5.0)}, "low <= high"),
    (dict(reward_preset="mine"), "reward_preset='mine'"),
    (dict(torso_actuation="hips"), "torso_actuation='hips'"),
    ({"terrain.kind": "moon"}, "terrain.kind='moon'"),
    ({"terrain": {"kind": "noisy", "ramp_range_deg": (-5.0, 5.0)}}, r"ramp_range_deg.*terrain kind 'noisy'"),
    (dict(ctrl_dt_s=0.0105), "integer multiple"),
    ({"reward.imitation_decay_alpha": 1.0}, "reward.imitation_decay_alpha"),
    ({"reward.imitation_vel_weights": (0.1, 0.1)}, "reward.imitation_vel_weights"),
    ({"command.speed_range_mps": (-1.0, 2.0)}, "command.speed_range_mps"),
    ({"terrain.noisy_resolution_m": 0.3}, "terrain.noisy_resolution_m"),
    ({"reward.torque_reduction": "max"}, "reward.torque_reduction"),
    ({"reward.contact_weight": -0.1}, "reward.contact_weight"),
    ({"reward.torso_pitch_weight": -0.5}, r"reward.torso_pitch_weight=-0.5.*>= 0"),
    ({"reward.torso_pitch_exp_scale": 0.0}, "reward.torso_pitch_exp_scale"),
    ({"reward.speed_wieght": 1.0}, r"no field 'reward.speed_wieght'.*'reward.speed_weight'"),
    ({"terrain": "noisy", "solver_loop": "scan"}, "solver.loop='scan'"),   # the flat layout's names, checked
    ({"terrain.rough_fraction": 0.5}, r"terrain.rough_fraction=0.5.*kind 'plane'"),
    ({"terrain": {"kind": "noisy", "noisy_contact": "hfield", "rough_fraction": 0.5}}, r"contact 'hfield'"),
    ({"terrain": {"kind": "noisy", "rough_fraction": 1.5}}, r"terrain.rough_fraction=1.5.*\[0, 1\]"),
    ({"terrain": {"kind": "noisy", "rough_fraction": 0.5, "rough_amplitude_range_m": (0.0, 0.3)}},
     r"terrain.rough_amplitude_range_m=\(0.0, 0.3\)"),
])
def test_bad_config_raises(overrides, match):
    with pytest.raises(ValueError, match=match):
        EnvConfig.build(overrides)


def test_paths_flat_names_and_group_dicts_build_the_same_config():
    """A config is built from paths, group dicts or the flat layout's names (older training configs) alike;
    ``replace`` keeps derived fields; a group passed as something else than its dataclass is refused."""
    by_path = EnvConfig.build({"terrain.kind": "noisy", "reset.rsi": False, "command.knots": 3,
                               "reward.speed_weight": 0.3, "solver.loop": "fixed"})
    by_group = EnvConfig.build({"terrain": {"kind": "noisy"}, "reset": {"rsi": False}, "command": {"knots": 3},
                                "reward": {"speed_weight": 0.3}, "solver": {"loop": "fixed"}})
    flat = EnvConfig.build({"terrain": "noisy", "rsi": False, "command_knots": 3, "speed_weight": 0.3,
                            "solver_loop": "fixed"})
    assert by_path == by_group == flat
    assert by_path.terrain.ramp_range_deg == (0.0, 0.0) and by_path.reward.speed_exp_scale == 3.0
    assert config_tree.flatten(by_path)["terrain.kind"] == "noisy"
    assert set(config_tree.flatten(by_path)) == set(config_tree.paths(EnvConfig))
    authors = EnvConfig().replace({"reward_preset": "authors"})
    assert authors.reward.speed_exp_scale == 3.0     # filled by the paper preset at construction, kept
    assert EnvConfig.build({"reward_preset": "authors"}).reward.speed_exp_scale == 2.0
    with pytest.raises(ValueError, match="EnvConfig.reward=.*expected a RewardConfig"):
        EnvConfig(reward={"speed_weight": 1.0})


def test_episode_param_checks(plane):
    env = plane[0]
    env.check_episode_params(speed_mps=np.array([0.0, 2.2]), ramp_rad=np.deg2rad([-15.0, 15.0]))
    with pytest.raises(ValueError, match="ramp_rad"):
        env.check_episode_params(ramp_rad=np.deg2rad([0.0, 16.0]))
    with pytest.raises(ValueError, match="speed_mps"):
        env.check_episode_params(speed_mps=np.array([-0.5]))
    with pytest.raises(ValueError, match="terrain_id"):
        env.check_episode_params(terrain_id=np.array([0]))  # plane env has no height fields


def test_presets_resolve_and_explicit_values_win():
    p, a = EnvConfig(), EnvConfig(reward_preset="authors")
    pr, ar = p.reward, a.reward
    assert pr.imitation_vel_weights == (0.15, 0.15, 0.05) and ar.imitation_vel_weights == (0.15, 0.15, 0.1)
    assert (pr.speed_exp_scale, ar.speed_exp_scale) == (3.0, 2.0)
    assert (pr.torque_reduction, ar.torque_reduction) == ("sum", "mean")
    assert (pr.contact_weight, ar.contact_weight) == (1.0, 0.6)
    assert pr.terminate_height_range_m == (0.75, 1.25) and ar.terminate_height_range_m == (0.8, 1.45)
    assert (p.command.speed_range_mps, a.command.speed_range_mps) == ((0.0, 2.0), (0.2, 2.2))
    assert (p.reset.rsi_window_s, a.reset.rsi_window_s) == (0.0, 0.5)
    assert EnvConfig.build({"reward_preset": "authors", "reward.speed_exp_scale": 3.0}).reward.speed_exp_scale == 3.0
    assert p.n_substeps == 10 and p.episode_steps == 300


def test_shipped_generator_period_is_plausible():
    assert 0.5 < float(reference.period_s(GEN, 1.2, jnp.array([0.94, 0.94]))) < 2.0


# ---------------------------------------------------------------- observation
def test_observation_layout():
    assert OBS_SIZE == 55
    assert [n for n, _ in OBS_LAYOUT] == ["v_cmd", "ramp", "v_com", "q_prev", "q", "q_ref", "q_ref_next",
                                          "q_ref_next10", "action_prev", "qdot", "qdot_ref"]
    assert [s for _, s in OBS_LAYOUT] == [1, 1, 1, 7, 7, 6, 6, 6, 7, 7, 6]
    ends = [OBS_SLICES[n].stop for n, _ in OBS_LAYOUT]
    assert ends[-1] == 55 and all(OBS_SLICES[n].start == (0 if i == 0 else ends[i - 1])
                                  for i, (n, _) in enumerate(OBS_LAYOUT))


def test_reset_observation_content(plane):
    env, reset, _ = plane
    ramps = jnp.linspace(-0.1, 0.1, N)
    speeds = jnp.linspace(0.3, 1.9, N)
    s = reset(jax.random.split(jax.random.PRNGKey(1), N), speeds, ramps)
    assert env.observation_size == 55 and env.action_size == 7 and s.obs.shape == (N, 55)
    o = lambda k: np.asarray(s.obs[:, OBS_SLICES[k]])
    np.testing.assert_allclose(o("v_cmd")[:, 0], speeds / 3, rtol=1e-6)
    np.testing.assert_allclose(o("ramp")[:, 0], ramps, rtol=1e-6)
    q7 = np.asarray(s.pipeline_state.qpos[:, 2:9])
    np.testing.assert_allclose(o("q"), q7 / np.pi, atol=1e-7)
    np.testing.assert_allclose(o("q_prev"), q7 / np.pi, atol=1e-7)
    np.testing.assert_allclose(o("qdot"), np.asarray(s.pipeline_state.qvel[:, 2:9]) / 10, atol=1e-7)
    for i in range(N):  # the reference at the env's own phase and speed, previews 10 ms and 100 ms ahead
        v, ph = float(speeds[i]), float(s.info["phase"][i])
        period = float(reference.period_s(GEN, v, jnp.array([0.94, 0.94])))
        for key, k in (("q_ref", 0), ("q_ref_next", 1), ("q_ref_next10", 10)):
            q, _ = reference.reference(GEN, v, jnp.array([0.94, 0.94]), ph + k * 0.01 / period)
            np.testing.assert_allclose(o(key)[i], np.asarray(q) / np.pi, atol=1e-5)
        _, qd = reference.reference(GEN, v, jnp.array([0.94, 0.94]), ph)
        np.testing.assert_allclose(o("qdot_ref")[i], np.asarray(qd) / 10, atol=1e-5)
    assert np.all(o("action_prev") == 0)


# ---------------------------------------------------------------- reward terms (hand computations)
ENV_CFG = EnvConfig()
CFG = ENV_CFG.reward                                 # the reward terms read the reward group
CFG_A = EnvConfig(reward_preset="authors").reward


def test_imitation_terms_by_hand():
    dq = jnp.array([0.1, -0.2, 0.3, 0.05, 0.4, -0.1])   # right hip, knee, ankle, left hip, knee, ankle
    dqd = jnp.array([1.0, 2.0, -3.0, -1.5, 0.5, 2.5])
    t = R.imitation(dq, dqd, 0.2, CFG)
    assert float(t["imitation_hip_pos"]) == pytest.approx(0.75 * math.exp(-5 * math.hypot(0.1, 0.05)), rel=1e-6)
    assert float(t["imitation_knee_pos"]) == pytest.approx(0.75 * math.exp(-5 * math.hypot(-0.2, 0.4)), rel=1e-6)
    assert float(t["imitation_ankle_pos"]) == pytest.approx(0.25 * math.exp(-5 * math.hypot(0.3, -0.1)), rel=1e-6)
    assert float(t["imitation_hip_vel"]) == pytest.approx(0.15 * math.exp(-0.2 * math.hypot(1.0, -1.5)), rel=1e-6)
    assert float(t["imitation_knee_vel"]) == pytest.approx(0.15 * math.exp(-0.2 * math.hypot(2.0, 0.5)), rel=1e-6)
    assert float(t["imitation_ankle_vel"]) == pytest.approx(0.05 * math.exp(-0.2 * math.hypot(-3.0, 2.5)), rel=1e-6)
    assert float(t["imitation_torso_pos"]) == 0.0     # no torso term in the paper's configurations
    torso = dataclasses.replace(CFG, torso_pitch_weight=0.5)
    for pitch in (0.2, -0.2):
        assert float(R.imitation(dq, dqd, pitch, torso)["imitation_torso_pos"]) == pytest.approx(
            0.5 * math.exp(-5 * 0.2), rel=1e-6)
    ta = R.imitation(dq, dqd, 0.2, CFG_A)
    assert float(ta["imitation_ankle_vel"]) == pytest.approx(0.1 * math.exp(-0.2 * math.hypot(-3.0, 2.5)), rel=1e-6)
    perfect = R.imitation(jnp.zeros(6), jnp.zeros(6), 0.0, CFG)
    assert sum(float(v) for v in perfect.values()) == pytest.approx(0.75 + 0.75 + 0.25 + 0.15 + 0.15 + 0.05)


@pytest.mark.parametrize("height, pitch, alive, term", [
    (1.10, 0.0, 0.5, False), (0.95, 0.3, 0.5, False), (1.25, -0.5, 0.5, False),  # inside the band
    (0.90, 0.0, -0.5, False), (0.76, 0.0, -0.5, False),                          # low band
    (0.74, 0.0, -100.0, True), (1.26, 0.0, -100.0, True),                        # height terminations
    (1.10, 0.91, -100.0, True), (1.10, -0.91, -100.0, True),                     # pitch terminations
])
def test_alive_and_termination_paper(height, pitch, alive, term):
    assert bool(R.terminated(jnp.float32(height), jnp.float32(pitch), CFG)) == term
    assert float(R.alive(jnp.float32(height), jnp.float32(pitch), CFG)) == pytest.approx(alive)
    assert (int(R.termination_cause(jnp.float32(height), jnp.float32(pitch), jnp.bool_(True), CFG)) > 0) == term


@pytest.mark.parametrize("height, pitch, finite, cause", [
    (1.10, 0.0, True, "none"), (1.10, 0.91, True, "pitch"), (0.74, 0.0, True, "low"), (1.26, 0.0, True, "high"),
    (0.74, -0.95, True, "pitch"),                      # two rules at once: the first of TERMINATION_CAUSES
    (1.10, 0.0, False, "non-finite"), (0.5, 2.0, False, "non-finite"),
])
def test_termination_cause_names_the_rule(height, pitch, finite, cause):
    """The paper's limits: |pitch| 0.9 rad, height 0.75-1.25 m."""
    code = R.termination_cause(jnp.float32(height), jnp.float32(pitch), jnp.bool_(finite), CFG)
    assert code.dtype == jnp.int32 and R.TERMINATION_CAUSES[int(code)] == cause


@pytest.mark.parametrize("height, pitch, alive, term", [
    (1.29, 0.0, 0.5, False), (0.97, 0.0, -0.5, False), (1.40, 0.0, -0.5, False), (0.81, 0.95, -0.5, False),
    (0.79, 0.0, -0.5, True), (1.46, 0.0, -0.5, True), (1.1, 0.99, 0.5, True),
])
def test_alive_and_termination_authors(height, pitch, alive, term):
    assert bool(R.terminated(jnp.float32(height), jnp.float32(pitch), CFG_A)) == term
    assert float(R.alive(jnp.float32(height), jnp.float32(pitch), CFG_A)) == pytest.approx(alive)


def test_gait_phase_and_contact_by_hand():
    sig = lambda x: 1 / (1 + math.exp(-x))
    F = lambda r, l: jnp.array([r, l], jnp.float32)
    assert [int(R.gait_phase(F(*f), 10.0)) for f in [(10, 10), (9.9, 50), (50, 9.9), (0, 0)]] == [0, 1, 2, 3]
    clear = jnp.array([0.12, 0.02])
    # double support: sigma(2 (c_L + c_R - 4))
    assert float(R.contact(F(300, 400), jnp.array([3.0, 4.0]), clear, CFG)) == pytest.approx(sig(2 * 3), rel=1e-6)
    # right swing: right foot clearance, left (stance) count
    want = 0.5 * sig(-20 * abs(0.12 - 0.15)) + 0.5 * sig(2 * (4 - 2))
    assert float(R.contact(F(2, 800), jnp.array([0.0, 4.0]), clear, CFG)) == pytest.approx(want, rel=1e-6)
    want = 0.5 * sig(-20 * abs(0.02 - 0.15)) + 0.5 * sig(2 * (1 - 2))
    assert float(R.contact(F(800, 0), jnp.array([1.0, 0.0]), clear, CFG)) == pytest.approx(want, rel=1e-6)
    assert float(R.contact(F(0, 0), jnp.array([0.0, 0.0]), clear, CFG)) == 0.0
    # the authors' code weights the term 0.6 (the paper's equation: 1)
    assert float(R.contact(F(300, 400), jnp.array([3.0, 4.0]), clear, CFG_A)) == pytest.approx(0.6 * sig(2 * 3),
                                                                                             rel=1e-6)


def test_speed_torque_and_total_by_hand():
    assert float(R.speed(jnp.float32(1.0), jnp.float32(1.4), CFG)) == pytest.approx(0.6 * math.exp(-3 * 0.4), rel=1e-6)
    assert float(R.speed(jnp.float32(1.0), jnp.float32(1.4), CFG_A)) == pytest.approx(0.6 * math.exp(-2 * 0.4), rel=1e-6)
    tau = jnp.array([100.0, -200.0, 50.0, 0.0, 10.0, -20.0, 30.0])
    assert float(R.torque(tau, CFG)) == pytest.approx(410 / 1000, rel=1e-6)
    assert float(R.torque(tau, CFG_A)) == pytest.approx(410 / 7 / 1000, rel=1e-6)
    terms = {k: jnp.float32(0.1 * (i + 1)) for i, k in enumerate(R.TERMS)}
    r_im = sum(0.1 * (i + 1) for i in range(7))    # six joint terms and the torso's
    r_gait = 0.8 + 0.9 + 1.0 - 1.1
    cfg = dataclasses.replace(CFG, imitation_decay_alpha=0.5)   # a RewardConfig's own field
    for p in (0.0, 0.4, 1.0):
        want = (1 - 0.5 * p) * r_im + (1 + 0.5 * p) * r_gait
        assert float(R.total(terms, jnp.float32(p), jnp.bool_(False), cfg)) == pytest.approx(want, rel=1e-5)
    # paper: -100 enters through r_alive; authors: the step's reward is -100
    assert float(R.total(terms, 0.0, jnp.bool_(True), CFG_A)) == -100.0
    assert float(R.total(terms, 0.0, jnp.bool_(True), CFG)) == pytest.approx(r_im + r_gait, rel=1e-5)
    # the PPO baseline: imitation terms are not rewarded
    baseline = dataclasses.replace(CFG, imitation_reward=False)
    assert float(R.total(terms, jnp.float32(0.0), jnp.bool_(False), baseline)) == pytest.approx(r_gait, rel=1e-5)


# ---------------------------------------------------------------- reset (RSI), ramps, steps
def _sphere_clearance(env, s):
    """Lowest point of every foot sphere above the env's ground, [batch, 8]."""
    g = env._sphere_geoms
    xyz = s.pipeline_state.geom_xpos[:, g]
    ground = jax.vmap(env.ground_height)(s.info, xyz[..., 0])
    return np.asarray(xyz[..., 2] - M.CONTACT_SPHERE_RADIUS_M - ground)


def test_rsi_start_and_per_env_ramps(plane):
    env, reset, step = plane
    ramps = jnp.deg2rad(jnp.array([-15.0, -10.0, -5.0, 0.0, 2.0, 5.0, 10.0, 15.0]))
    s = reset(jax.random.split(jax.random.PRNGKey(2), N), jnp.full((N,), 1.2), ramps)
    clear = _sphere_clearance(env, s)
    np.testing.assert_allclose(clear.min(axis=1), 0.02, atol=1e-5)  # lowest foot point 2 cm above the ground
    per_foot = clear.reshape(N, 2, 4).min(axis=2)                  # lowest point of each foot
    assert np.all(per_foot < 0.30)                                 # both feet near the ground (even on 15 deg)
    phases = np.asarray(s.info["phase"])
    assert np.unique(phases.round(4)).size == N and np.all((phases >= 0) & (phases < 1))
    for i in range(N):  # joints and joint velocities from the reference (RSI)
        q, qd = reference.reference(GEN, 1.2, jnp.array([0.94, 0.94]), phases[i])
        lo, hi = env._jnt_range[1:, 0] + 1e-3, env._jnt_range[1:, 1] - 1e-3
        np.testing.assert_allclose(s.pipeline_state.qpos[i, 3:9], np.clip(q, lo, hi), atol=1e-5)
        np.testing.assert_allclose(s.pipeline_state.qvel[i, 3:9], qd, atol=1e-4)
    # a few zero-torque steps: the feet land without penetrating more than 1 cm, each on its own ramp
    for _ in range(3):
        s = step(s, jnp.zeros((N, 7)))
    c = s.pipeline_state._impl.contact
    dist = np.asarray(c.dist)
    assert dist.min() > -0.01
    normals = np.asarray(c.frame[:, :, 0])          # [N, ncon, 3], contact normal = the floor's normal
    want = np.stack([-np.sin(ramps), np.zeros(N), np.cos(ramps)], -1)
    np.testing.assert_allclose(normals, np.broadcast_to(want[:, None], normals.shape), atol=1e-5)
    assert np.all(np.asarray(s.info["step"]) == 3)
    # the evaluation's reference (env.reference_angles, the imitation metrics' target) is the one the imitation
    # reward compares the joints with: its knee term, recomputed from it, equals the step's reward term
    ref = env.reference_angles(1.2, np.asarray(s.info["phase"]))                 # [N, 6]
    q = np.asarray(s.pipeline_state.qpos[:, 3:9])
    knee = 0.75 * np.exp(-5.0 * np.hypot(ref[:, 1] - q[:, 1], ref[:, 4] - q[:, 4]))
    np.testing.assert_allclose(np.asarray(s.metrics["reward/imitation_knee_pos"]), knee, rtol=1e-4, atol=1e-6)
    # the phase advances by ctrl_dt / period each step
    period = float(reference.period_s(GEN, 1.2, jnp.array([0.94, 0.94])))
    np.testing.assert_allclose(np.asarray(s.info["phase"]), np.mod(phases + 3 * 0.01 / period, 1), atol=1e-5)
    # torso quantities relative to the ramp under the torso
    x, z = np.asarray(s.pipeline_state.qpos[:, 0]), np.asarray(s.pipeline_state.qpos[:, 1])
    np.testing.assert_allclose(s.metrics["height_m"], z - x * np.tan(ramps), atol=1e-5)


def test_step_metrics_by_hand(plane):
    env, reset, step = plane
    s0 = reset(jax.random.split(jax.random.PRNGKey(3), N), jnp.full((N,), 0.8), jnp.zeros(N))
    a = jax.random.uniform(jax.random.PRNGKey(4), (N, 7), minval=-1.0, maxval=1.0)
    s1 = step(s0, a)
    assert set(f"reward/{k}" for k in R.TERMS) <= set(s1.metrics)
    v = (s1.pipeline_state.qpos[:, 0] - s0.pipeline_state.qpos[:, 0]) / 0.01
    np.testing.assert_allclose(s1.metrics["speed_mps"], v, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(s1.metrics["reward/speed"], 0.6 * np.exp(-3 * np.abs(v - 0.8)), rtol=1e-5)
    # the filtered torque after 10 substeps of tau = 0.75 target + 0.25 tau: (1 - 0.25^10) target
    tau = np.asarray(a) * np.asarray(M.MAX_TORQUE_NM) * (1 - 0.25 ** 10)
    np.testing.assert_allclose(s1.info["tau_nm"], tau, rtol=1e-5)
    np.testing.assert_allclose(s1.metrics["reward/torque"], np.abs(tau).sum(1) / 1000, rtol=1e-5)
    np.testing.assert_allclose(s1.obs[:, OBS_SLICES["action_prev"]], a, atol=1e-7)
    np.testing.assert_allclose(s1.obs[:, OBS_SLICES["q_prev"]], s0.pipeline_state.qpos[:, 2:9] / np.pi, atol=1e-7)
    terms = {k: s1.metrics[f"reward/{k}"] for k in R.TERMS}
    want = jax.vmap(lambda t, d: R.total(t, 0.0, d, CFG))(terms, s1.metrics["terminated"] > 0)
    np.testing.assert_allclose(s1.reward, want, rtol=1e-5)
    # after landing (the RSI drop is 2 cm) the feet's normal forces carry the robot (weight 883 N)
    total, s1 = [], s0
    for _ in range(20):
        s1 = step(s1, jnp.zeros((N, 7)))
        fr, fl = np.asarray(s1.metrics["force_right_n"]), np.asarray(s1.metrics["force_left_n"])
        assert np.all(fr >= 0) and np.all(fl >= 0)
        phase = np.where((fr >= 10) & (fl >= 10), 0, np.where(fl >= 10, 1, np.where(fr >= 10, 2, 3)))
        np.testing.assert_array_equal(np.asarray(s1.metrics["gait_phase"]), phase)
        total.append(fr + fl)
    assert np.all(np.max(total, axis=0) > 300)


def test_terminations_and_truncation(plane):
    env, reset, step = plane
    s = reset(jax.random.split(jax.random.PRNGKey(5), N), jnp.full((N,), 1.0), jnp.zeros(N))
    qpos = s.pipeline_state.qpos
    qpos = qpos.at[0, 2].set(0.95)          # torso pitch beyond 0.9
    qpos = qpos.at[1, 2].set(-0.95)
    qpos = qpos.at[2, 1].add(0.3)           # torso 1.43 m above the ground: above 1.25
    qpos = qpos.at[3, 1].add(-0.5)          # torso below 0.75 (feet deep in the ground)
    s = s.replace(pipeline_state=s.pipeline_state.replace(qpos=qpos))
    s1 = step(s, jnp.zeros((N, 7)))
    np.testing.assert_array_equal(np.asarray(s1.metrics["terminated"][:4]), 1.0)
    causes = [R.TERMINATION_CAUSES[c] for c in np.asarray(s1.info["termination_cause"])]
    assert causes[:4] == ["pitch", "pitch", "high", "low"] and set(causes[4:]) == {"none"}
    assert int(s.info["termination_cause"][0]) == 0                  # reset: nothing has ended
    np.testing.assert_array_equal(np.asarray(s1.done[:4]), 1.0)
    np.testing.assert_allclose(s1.metrics["reward/alive"][:4], -100.0)
    assert np.all(np.asarray(s1.metrics["terminated"][4:]) == 0) and np.all(np.asarray(s1.info["truncation"]) == 0)
    # truncation at the episode length: info["truncation"] and done, not "terminated"
    s2 = s1.replace(info={**s1.info, "step": jnp.full((N,), ENV_CFG.episode_steps - 1, jnp.int32)})
    s3 = step(s2, jnp.zeros((N, 7)))
    np.testing.assert_array_equal(np.asarray(s3.done), 1.0)
    alive = np.asarray(s3.metrics["terminated"]) == 0
    np.testing.assert_array_equal(np.asarray(s3.info["truncation"])[alive], 1.0)
    np.testing.assert_array_equal(np.asarray(s3.info["truncation"])[~alive], 0.0)


def test_no_reference_ablation_zeros_reference_in_observation(plane):
    _, reset, _ = plane
    noref = BipedEnv(generator=GEN, reference_in_observation=False, imitation_reward=False)
    keys = jax.random.split(jax.random.PRNGKey(3), N)
    speeds, ramps = jnp.linspace(0.5, 1.5, N), jnp.zeros(N)
    obs_ref = reset(keys, speeds, ramps).obs[0]
    obs = jax.jit(jax.vmap(noref.reset))(keys, speeds, ramps).obs[0]
    ref_parts = ("q_ref", "q_ref_next", "q_ref_next10", "qdot_ref")
    for name in ref_parts:
        np.testing.assert_array_equal(obs[OBS_SLICES[name]], 0.0)
        assert float(jnp.abs(obs_ref[OBS_SLICES[name]]).max()) > 0  # the reference itself is not zero
    other = [n for n, _ in OBS_LAYOUT if n not in ref_parts]
    for name in other:
        np.testing.assert_allclose(obs[OBS_SLICES[name]], obs_ref[OBS_SLICES[name]], atol=1e-6)
    with pytest.raises(ValueError, match="reference_in_observation"):
        EnvConfig(reference_in_observation="no")


def test_rsi_switch_window_and_speed_profile():
    keys = jax.random.split(jax.random.PRNGKey(6), 64)
    off = BipedEnv(generator=GEN, rsi=False, command_knots=3, command_knot_dt_s=0.02)
    np.testing.assert_array_equal(jax.vmap(off.initial_phase, (0, None))(keys, 1.1), 0.0)
    paper = jax.vmap(BipedEnv(generator=GEN).initial_phase, (0, None))(keys, 1.1)
    authors = jax.vmap(BipedEnv(generator=GEN, reward_preset="authors").initial_phase, (0, None))(keys, 1.1)
    assert float(paper.max()) > 0.9 and float(authors.max()) <= 0.5 / 1.1 + 1e-6  # first 0.5 s of the cycle
    info = {"speed_knots_mps": jnp.array([0.5, 1.5, 2.0])}
    t = jnp.array([0.0, 0.01, 0.02, 0.03, 0.1])
    np.testing.assert_allclose(jax.vmap(off.command, (None, 0))(info, t), [0.5, 1.0, 1.5, 1.75, 2.0], rtol=1e-6)
    with pytest.raises(ValueError, match=r"speed_profile_mps.*\(3,\)"):
        off.reset(jax.random.PRNGKey(0), speed_profile_mps=jnp.ones(2))


def test_member_values_as_arrays_give_what_the_members_own_configs_give(plane):
    """A population's members share one program; their numbers (config.MEMBER_DATA_FIELDS) enter it as traced
    arrays. Each member's reset (RSI switch and window, reference switch) and reward (decay alpha, imitation
    switch, speed weight) equal those of an environment built with that member's own config."""
    env, reset, _ = plane
    members = [{"reset.rsi": True, "reference_in_observation": True, "reset.rsi_window_s": 0.0},  # the fixture's
               {"reset.rsi": False, "reference_in_observation": False, "reset.rsi_window_s": 0.0},
               {"reset.rsi": True, "reference_in_observation": True, "reset.rsi_window_s": 0.3}]
    values = {k: jnp.asarray([m[k] for m in members]) for k in members[0]}
    keys = jax.random.split(jax.random.PRNGKey(4), N)
    speeds, ramps = jnp.full((N,), 1.2), jnp.zeros(N)
    got = jax.jit(jax.vmap(lambda v: jax.vmap(env.with_member_values(v).reset)(keys, speeds, ramps)))(values)
    wants = [reset(keys, speeds, ramps), jax.jit(jax.vmap(BipedEnv(EnvConfig.build(members[1]), generator=GEN).reset))(
        keys, speeds, ramps)]
    for i, want in enumerate(wants):
        np.testing.assert_allclose(got.obs[i], want.obs, atol=1e-6)
        np.testing.assert_allclose(got.info["phase"][i], want.info["phase"], atol=1e-7)
    assert float(jnp.abs(got.info["phase"][1]).max()) == 0.0
    # a 0.3 s window: phases within 0.3 s / the period of the cycle, where the whole cycle reaches past it
    period = float(reference.period_s(GEN, 1.2, jnp.array([0.94, 0.94])))
    assert float(got.info["phase"][2].max()) <= 0.3 / period + 1e-6 < float(got.info["phase"][0].max())
    terms = {k: jnp.float32(0.1 * (i + 1)) for i, k in enumerate(R.TERMS)}
    cfgs = [dataclasses.replace(CFG, imitation_decay_alpha=a, imitation_reward=r, speed_weight=w)
            for a, r, w in ((0.0, True, 0.6), (0.5, True, 0.6), (0.25, False, 0.3))]
    vals = {k: jnp.asarray([getattr(c, k) for c in cfgs]) for k in ("imitation_decay_alpha", "imitation_reward",
                                                                    "speed_weight")}
    def reward(cfg):
        return R.total(terms, jnp.float32(0.4), jnp.bool_(False), cfg), R.speed(1.0, 1.4, cfg)
    got_r = jax.vmap(lambda v: reward(config_tree.with_values(CFG, v)))(vals)
    for i, c in enumerate(cfgs):
        np.testing.assert_allclose([got_r[0][i], got_r[1][i]], reward(c), rtol=1e-6)
    with pytest.raises(ValueError, match="torso_actuation.*not member data"):
        env.with_member_values({"torso_actuation": "none"})


def test_256_envs_20_steps_no_nan_torso_none():
    env = BipedEnv(generator=GEN, torso_actuation="none", reward_preset="authors")
    assert env.action_size == 6 and env.observation_size == 55
    n = 256
    reset, step = jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))
    s = reset(jax.random.split(jax.random.PRNGKey(7), n))
    ramps = np.asarray(s.info["ramp_rad"])
    assert np.all(np.abs(ramps) <= np.deg2rad(5) + 1e-6) and ramps.std() > 0.01
    key = jax.random.PRNGKey(8)
    for _ in range(20):
        key, k = jax.random.split(key)
        s = step(s, jax.random.uniform(k, (n, 6), minval=-1, maxval=1))
        assert np.all(np.isfinite(np.asarray(s.obs))) and np.all(np.isfinite(np.asarray(s.reward)))
    assert np.all(np.asarray(s.obs[:, OBS_SLICES["action_prev"].start]) == 0)  # no torso action in "none"
    assert np.all(np.asarray(s.info["step"]) == 20)


@pytest.mark.parametrize("contact", T.NOISY_CONTACTS)
def test_noisy_terrain_per_env_height_fields(contact, noisy_envs):
    env, reset, step = noisy_envs(contact)
    assert env.config.terrain.ramp_range_deg == (0.0, 0.0)
    n = N       # the batch size of the zero-amplitude test below, which shares the planes' compiled step
    ids = jnp.array([T.terrain_id("NP0", 2.0), T.terrain_id("NP0", 2.0), T.terrain_id("NP1", 1.0), 0,
                     T.terrain_id("NP1", 0.5), T.terrain_id("NP0", 1.0), T.terrain_id("NP1", 2.0),
                     T.terrain_id("NP0", 0.5)])
    amps = jnp.array([0.0, 0.05, 0.1, 0.2, 0.03, 0.15, 0.12, 0.07])
    s = reset(jax.random.split(jax.random.PRNGKey(9), n), jnp.full((n,), 1.0), None, None, ids, amps)
    clear = _sphere_clearance(env, s)
    np.testing.assert_allclose(clear.min(axis=1), 0.02, atol=1e-5)   # flat start: same as the plane
    s = step(s, jnp.zeros((n, 7)))
    assert np.asarray(s.pipeline_state._impl.contact.dist).min() > -0.01
    # move every robot to x = 6 m (rough terrain), lower it until its lowest sphere penetrates 1 mm, and check
    # MJX's height-field contact distances against ground_height
    g = env._sphere_geoms

    def touch_down(info, qpos):
        m = env.model_for(info)
        qpos = qpos.at[0].set(6.0)
        d = mjx.kinematics(m, mjx.make_data(m).replace(qpos=qpos))
        xyz = d.geom_xpos[g]
        vertical = xyz[:, 2] - M.CONTACT_SPHERE_RADIUS_M - env.ground_height(info, xyz[:, 0])
        d = mjx.kinematics(m, d.replace(qpos=qpos.at[1].add(-vertical.min() - 1e-3)))
        xyz = d.geom_xpos[g]
        vertical = xyz[:, 2] - M.CONTACT_SPHERE_RADIUS_M - env.ground_height(info, xyz[:, 0])
        if contact == "planes":
            m = env.with_ground_planes(m, d, env.terrain_profile(info))
            d = mjx.kinematics(m, d)
        # steepest terrain slope within 10 cm of each sphere
        near = xyz[:, 0:1] + jnp.linspace(-0.1, 0.1, 9)[None]
        slope = jnp.abs(jnp.diff(env.ground_height(info, near), axis=1)).max(axis=1) / 0.025
        return (mjx.collision(m, d)._impl.contact.dist, vertical, slope,
                env.ground_height(info, jnp.float32(6.0)))

    dist, vertical, slope, ground_x0 = jax.jit(jax.vmap(touch_down))(s.info, s.pipeline_state.qpos)
    dist, vertical, slope = np.asarray(dist), np.asarray(vertical), np.asarray(slope)  # [n, ncon], [n, 8], [n, 8]
    con = np.asarray(env._con_sphere)                                                # [ncon, 8]
    assert con.shape == ((8, 8) if contact == "planes" else (32, 8))
    per_sphere = np.where(con[None] > 0, dist[..., None], np.inf).min(axis=1)        # [n, 8]
    touching = vertical < 0
    assert touching.any(axis=1).all()
    # penetration of a 1 cm sphere measured vertically vs along the surface normal differs by up to
    # r (1 - cos(slope angle)) (1 mm at 25 deg); on flat ground they agree
    cos = 1.0 / np.sqrt(1.0 + slope ** 2)
    tol = M.CONTACT_SPHERE_RADIUS_M * (1.0 - cos) + 2e-4
    assert np.all(np.abs(per_sphere - vertical)[touching] <= tol[touching])
    assert np.all(per_sphere[vertical > 0.02] > 0.01)  # spheres clear of the terrain get no contact
    assert len(set(np.round(np.asarray(ground_x0), 4))) == n  # each env really has its own terrain


def test_noisy_planes_at_zero_amplitude_are_the_flat_floor_and_its_ramps(plane, noisy_envs):
    """The per-sphere ground planes on a zero-amplitude noisy plane, with a ramp added to the profile,
    reproduce the plane terrain's trajectory on flat ground and on ramps (same contacts, one per sphere; only
    round-off from the posed planes differs): what lets the evaluation run flat, ramp and noisy trials in one
    batch. (Both stepped by the module's compiled steps, N environments each.) Over 20 control steps: later, a
    contact that begins within round-off of zero distance can start a step apart in the two, and the trajectories
    part by millimetres (docs/performance.md, test suite log)."""
    flat, flat_reset, flat_step = plane
    noisy, noisy_reset, noisy_step = noisy_envs("planes")
    n, steps = N, 20
    keys = jax.random.split(jax.random.PRNGKey(11), n)
    ramps = jnp.deg2rad(jnp.array([0.0, 8.0, -12.0, 15.0, -15.0, 4.0, -6.0, 11.0]))
    speeds = jnp.ones(n)
    actions = 0.3 * jax.random.normal(jax.random.PRNGKey(12), (steps, n, flat.action_size))

    def rollout(s, step):
        out = []
        for a in actions:
            s = step(s, a)
            out.append((s.pipeline_state.qpos, s.metrics["force_right_n"] + s.metrics["force_left_n"],
                        s.metrics["height_m"], s.obs))
        return [jnp.stack(x) for x in zip(*out)]          # each [steps, n, ...]

    q_flat, f_flat, h_flat, o_flat = rollout(flat_reset(keys, speeds, ramps), flat_step)
    q_noisy, f_noisy, h_noisy, o_noisy = rollout(noisy_reset(keys, speeds, ramps, None, None, jnp.zeros(n)),
                                                 noisy_step)
    assert float(jnp.max(f_flat)) > 500.0                       # the feet carry the robot
    assert float(jnp.ptp(q_flat[-1, :, 1])) > 0.05              # the ramps differ: the robots stand at other heights
    np.testing.assert_allclose(np.asarray(q_noisy), np.asarray(q_flat), atol=5e-4)
    np.testing.assert_allclose(np.asarray(f_noisy), np.asarray(f_flat), atol=0.02 * float(jnp.max(f_flat)))
    np.testing.assert_allclose(np.asarray(h_noisy), np.asarray(h_flat), atol=5e-4)
    np.testing.assert_allclose(np.asarray(o_noisy[..., OBS_SLICES["ramp"]])[..., 0],
                               np.broadcast_to(np.asarray(ramps), (steps, n)), rtol=1e-6)
    with pytest.raises(ValueError, match="hfield"):
        noisy_envs("hfield")[0].check_episode_params(ramp_rad=np.array([0.1]))


def test_rough_ground_training_draw():
    """Rough-ground training (``terrain.rough_fraction``): about that fraction of episodes on the training
    realisations (never NP0 / NP1's rows) at amplitudes within the range and no ramp; the others on the paper's
    ground (amplitude 0, ramps within +-5 deg); explicit terrain arguments replace the draw; the evaluation's
    environment of such a policy draws nothing."""
    env = BipedEnv(generator=GEN, terrain={"kind": "noisy", "rough_fraction": 0.3,
                                           "rough_amplitude_range_m": (0.02, 0.08)})
    assert env.config.terrain.ramp_range_deg == (-5.0, 5.0)
    n = 400
    draw = jax.jit(jax.vmap(lambda k: env._draw_rough(k, jax.random.uniform(k, (), minval=-0.08, maxval=0.08))))
    ramp, tid, amp = (np.asarray(x) for x in draw(jax.random.split(jax.random.PRNGKey(3), n)))
    first, stop = T.training_terrain_ids()
    rough = amp > 0
    assert abs(rough.mean() - 0.3) < 4 * np.sqrt(0.3 * 0.7 / n)
    assert np.all((tid[rough] >= first) & (tid[rough] < stop)) and len(set(tid[rough])) > 8
    assert np.all((amp[rough] >= 0.02) & (amp[rough] <= 0.08)) and np.all(ramp[rough] == 0.0)
    assert np.all(amp[~rough] == 0.0) and np.abs(ramp[~rough]).max() > 0.02
    other = BipedEnv(generator=GEN, terrain={"kind": "noisy", "rough_fraction": 0.6})   # a member's numbers, traced
    member = jax.jit(jax.vmap(lambda k, f, r: other.with_member_values(
        {"terrain.rough_fraction": f, "terrain.rough_amplitude_range_m": r})._draw_rough(
            k, jax.random.uniform(k, (), minval=-0.08, maxval=0.08)), in_axes=(0, None, None)))
    for a, b in zip(member(jax.random.split(jax.random.PRNGKey(3), n), 0.3, jnp.array([0.02, 0.08])),
                    (ramp, tid, amp)):
        np.testing.assert_allclose(np.asarray(a), b, rtol=1e-6)
    table, keys = T.noisy_plane_table(training=True)
    np.testing.assert_array_equal(table[:first], T.noisy_plane_table()[0])     # NP0 / NP1 keep their rows
    assert keys[first][0] == "TR0" and len(table) == stop
    gap = np.abs(table[first:, None] - table[None, :first]).max(axis=-1)          # [training rows, NP rows]
    assert gap.min() > 0.5                                                        # no training row is an NP row
    # the draw inside reset: no terrain arguments draws, explicit ones replace the draw
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(5), 16))
    tid, amp, ramp = (np.asarray(s.info[k]) for k in ("terrain_id", "terrain_amplitude_m", "ramp_rad"))
    rough = amp > 0
    assert 0 < rough.sum() < 16 and np.all((tid[rough] >= first) & (ramp[rough] == 0.0))
    assert np.all(tid[~rough] == env._default_terrain_id) and np.all(np.isfinite(np.asarray(s.obs)))
    s = env.reset(jax.random.PRNGKey(0), terrain_id=T.terrain_id("NP1", 1.0), terrain_amplitude_m=0.05)
    assert int(s.info["terrain_id"]) == T.terrain_id("NP1", 1.0)
    assert float(s.info["terrain_amplitude_m"]) == pytest.approx(0.05)

    class _Policy:
        label, env_overrides = "rough", {"terrain.kind": "noisy", "terrain.rough_fraction": 0.3}
    from mjx_biped.eval import demos, suite
    noisy = [d for d in demos.make_demos(("noisy",)) if d.name == "noisy"]
    assert suite.env_config_for(_Policy, "noisy", noisy).terrain.rough_fraction == 0.0
    assert suite.env_config_for(_Policy, "plane", noisy).terrain.kind == "plane"
