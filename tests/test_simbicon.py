"""SIMBICON baseline: state machine, torque law, features against MuJoCo C, walking in MJX and in MuJoCo C by
the same controller code, CMA-ES on a tiny problem, the parameter file."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from mjx_biped import model as model_lib
from mjx_biped.baselines import optimise as opt
from mjx_biped.baselines import simbicon as S

P0 = S.SimbiconParams()
VEC0 = jnp.asarray(P0.vector(), jnp.float32)


def _features(**kw):
    base = dict(q=jnp.zeros(7), qd=jnp.zeros(7), com_x_m=jnp.float32(0.0), com_vx_mps=jnp.float32(0.0),
                ankle_x_m=jnp.zeros(2), force_n=jnp.zeros(2), speed_cmd_mps=jnp.float32(1.0))
    base.update({k: jnp.asarray(v, jnp.float32) for k, v in kw.items()})
    return S.Features(**base)


def test_state_machine_switches_on_time_then_on_swing_foot_contact():
    dt = 0.01
    adv = jax.jit(lambda fsm, f: S.advance_fsm(VEC0, fsm, f, dt))
    fsm = S.initial_fsm(_features(ankle_x_m=[-0.2, 0.1]))          # right foot behind: right swings
    assert int(fsm.state) == 0
    assert int(S.initial_fsm(_features(ankle_x_m=[0.1, -0.2])).state) == 2
    loaded = _features(force_n=[500.0, 500.0])                     # both feet loaded: a timed state ignores it
    states = []
    for _ in range(40):
        fsm = adv(fsm, loaded)
        states.append(int(fsm.state))
    n0 = int(round(P0.state_duration_s / dt))
    assert states[:n0 - 1] == [0] * (n0 - 1) and states[n0 - 1] == 1    # left after state_duration_s
    # state 1 waits for the RIGHT (swing) foot: the left foot's load does not end it
    fsm = S.Fsm(jnp.int32(1), jnp.float32(0.0))
    for _ in range(100):
        fsm = adv(fsm, _features(force_n=[0.0, 800.0]))
    assert int(fsm.state) == 1 and float(fsm.time_s) == pytest.approx(1.0, abs=1e-4)
    fsm = adv(fsm, _features(force_n=[P0.contact_force_n + 1.0, 800.0]))
    assert int(fsm.state) == 2 and float(fsm.time_s) == 0.0
    # the mirrored late state ends on the LEFT foot, back to state 0
    fsm = adv(S.Fsm(jnp.int32(3), jnp.float32(0.2)), _features(force_n=[800.0, 0.0]))
    assert int(fsm.state) == 3
    fsm = adv(fsm, _features(force_n=[800.0, 50.0]))
    assert int(fsm.state) == 0


@pytest.mark.parametrize("state", [0, 1, 2, 3])
def test_torque_law_matches_simbicon_written_out(state):
    """The LinearFeedback rows against SIMBICON's torques computed by hand for a random robot state."""
    rng = np.random.default_rng(state)
    q, qd = rng.normal(0, 0.3, 7), rng.normal(0, 1.0, 7)
    com_x, com_v, ankles = 0.05, 0.9, np.array([0.12, -0.15])
    f = _features(q=q, qd=qd, com_x_m=com_x, com_vx_mps=com_v, ankle_x_m=ankles)
    fb = S.feedback(VEC0, S.Fsm(jnp.int32(state), jnp.float32(0.0)), f)
    tau = np.asarray(fb.bias_nm) + np.asarray(fb.gain_q) @ q + np.asarray(fb.gain_qd) @ qd

    p = P0
    phase = "late" if state % 2 else "early"
    g = lambda k: getattr(p, f"{phase}_{k}")
    sw, st = (1, 4) if state < 2 else (4, 1)                      # first joint of the swing / stance leg
    d = com_x - ankles[1 if state < 2 else 0]                        # CoM ahead of the STANCE ankle
    want = np.zeros(7)
    theta = g("swing_hip_rad") + g("cd") * d + g("cv") * com_v
    want[sw] = p.kp_hip * (theta - (q[0] + q[sw])) - p.kd_hip * (qd[0] + qd[sw])      # world-frame swing hip
    torso = p.kp_torso * (g("torso_rad") - q[0]) - p.kd_torso * qd[0]
    want[st] = -torso - want[sw]                                                       # torso via stance hip
    want[sw + 1] = p.kp_knee * (g("swing_knee_rad") - q[sw + 1]) - p.kd_knee * qd[sw + 1]
    want[sw + 2] = p.kp_ankle * (g("swing_ankle_rad") - q[sw + 2]) - p.kd_ankle * qd[sw + 2]
    want[st + 1] = p.kp_knee * (g("stance_knee_rad") - q[st + 1]) - p.kd_knee * qd[st + 1]
    want[st + 2] = p.kp_ankle * (g("stance_ankle_rad") - q[st + 2]) - p.kd_ankle * qd[st + 2]
    np.testing.assert_allclose(tau, want[1:], rtol=1e-4, atol=1e-3)


def test_features_match_mujoco_c_centre_of_mass():
    """CoM position and velocity from (subtree_com, cvel, xipos) against MuJoCo C's own subtree quantities."""
    m = model_lib.load_model("none")
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    d.qpos[:] = np.r_[0.3, 1.1, rng.normal(0, 0.4, 7)]
    d.qvel[:] = rng.normal(0, 1.0, m.nv)
    mujoco.mj_forward(m, d)
    mujoco.mj_subtreeVel(m, d)
    f = S.features_from_data(S.BodyConstants.of(m), d.qpos, d.qvel, d.subtree_com, d.cvel, d.xipos, d.xanchor,
                             np.zeros(2), 1.0)
    assert f.com_x_m == pytest.approx(d.subtree_com[0, 0], abs=1e-9)
    assert f.com_vx_mps == pytest.approx(d.subtree_linvel[1, 0], abs=1e-9)
    for side, name in enumerate(("right_ankle", "left_ankle")):
        assert f.ankle_x_m[side] == pytest.approx(d.xanchor[m.joint(name).id, 0], abs=1e-12)


@pytest.fixture(scope="module")
def default_walks():
    """SIMBICON's default parameters from the same start (1 m/s, reference pose at phase 0) in MJX - through
    the evaluation's rollout code (``rollout.policy_scan`` with the policy adapter) - and in MuJoCo C."""
    from mjx_biped.env.biped import BipedEnv
    from mjx_biped.eval import rollout
    env = BipedEnv(torso_actuation="none", rsi=False, rsi_root_velocity="command", episode_length_s=12.0)
    pol = S.SimbiconPolicy(S.SimbiconTable.default(), label="SIMBICON defaults", source="test")
    steps = 1100
    rec = lambda s: {"qpos": s.pipeline_state.qpos, "terminated": s.metrics["terminated"]}
    state = jax.jit(jax.vmap(lambda k: env.reset(k, speed_mps=1.0, ramp_rad=0.0)))(jax.random.PRNGKey(0)[None])
    _, r = jax.jit(rollout.policy_scan(env, pol, steps, rec))(pol.params, pol.normalizer, state,
                                                            pol.nets.initial_carry(1), jnp.ones(1))
    c = S.run_mujoco(pol.table, np.asarray(state.pipeline_state.qpos[0]), np.asarray(state.pipeline_state.qvel[0]),
                     steps, speed_mps=1.0)
    return np.asarray(r["qpos"])[:, 0], np.asarray(r["terminated"])[:, 0], c


def test_default_simbicon_walks_10m_in_mjx_and_mujoco_c(default_walks):
    q_mjx, term, c = default_walks
    dt = 0.01
    for name, q in (("MJX", q_mjx), ("MuJoCo C", c["qpos"][1:])):
        assert q[-1, 0] > 10.0, f"{name}: walked {q[-1, 0]:.2f} m in {len(q) * dt:.0f} s"
        assert q[:, 1].min() > 1.0 and np.abs(q[:, 2]).max() < 0.5, f"{name}: torso fell or pitched"
        speed = (q[-1, 0] - q[99, 0]) / ((len(q) - 100) * dt)
        assert 0.8 < speed < 1.3, f"{name}: natural speed {speed:.2f} m/s"
    assert term.max() == 0
    assert set(np.unique(c["fsm_state"])) == {0, 1, 2, 3}
    # the same law on both simulators: the first 0.5 s agree closely (float32 MJX, float64 MuJoCo C)
    assert np.abs(q_mjx[:50] - c["qpos"][1:51]).max() < 0.1


def test_cmaes_improves_the_objective_on_a_tiny_problem():
    cfg = opt.OptimiseConfig(speeds_mps=(1.0,), generations=3, population_size=6, trials=1, horizon_s=1.5,
                             warmup_s=0.5, validation_ramps_deg=(0.0, -3.0), seed=0)
    logs = []
    table = opt.optimise(cfg, log=logs.append)
    v = table.info["validation"][0]
    assert v["kept"] != "default"
    assert v[v["kept"]]["objective"] < v["default"]["objective"]          # from rest the defaults fall back
    assert len(table.info["history"]) == 3 and any(line.startswith("gen   3/3") for line in logs)
    kept = table.params[0]
    changed = [f for f in opt.OPTIMISED_FIELDS if getattr(kept, f) != getattr(P0, f)]
    assert changed and all(getattr(kept, f) == getattr(P0, f) for f in S.FIELDS if f not in opt.OPTIMISED_FIELDS)


def test_config_errors_name_the_field():
    with pytest.raises(ValueError, match="speeds_mps"):
        opt.OptimiseConfig(speeds_mps=(1.0, 0.5))
    with pytest.raises(ValueError, match="population_size"):
        opt.OptimiseConfig(population_size=2)
    with pytest.raises(ValueError, match="fields"):
        opt.OptimiseConfig(fields=("kp_hip",))
    with pytest.raises(ValueError, match="state_duration_s"):
        S.SimbiconParams(state_duration_s=0.0)
    with pytest.raises(ValueError, match="kd_knee"):
        S.SimbiconParams(kd_knee=float("nan"))


def test_parameter_file_round_trips_and_malformed_files_are_named(tmp_path):
    table = S.SimbiconTable((0.5, 1.5), (P0, dataclasses.replace(P0, late_cd=1.7)), {"source": "test"})
    path = S.save(table, tmp_path / "s.json")
    back = S.load(path)
    assert back == table
    np.testing.assert_allclose(S.params_at(back.arrays(), 1.0)[S.FIELDS.index("late_cd")], (2.2 + 1.7) / 2,
                               rtol=1e-6)
    np.testing.assert_allclose(S.params_at(back.arrays(), 9.0)[S.FIELDS.index("late_cd")], 1.7, rtol=1e-6)
    good = json.loads(path.read_text())
    cases = {
        "format": dict(good, format="other/1"),
        "lacks": dict(good, params=[{k: v for k, v in good["params"][0].items() if k != "late_cd"},
                                    good["params"][1]]),
        "strictly increasing": dict(good, speeds_mps=[1.5, 0.5]),
        "for 2 parameter sets": dict(good, speeds_mps=[0.5, 1.0, 1.5]),
        "state_duration_s": dict(good, params=[dict(good["params"][0], state_duration_s=-1), good["params"][1]]),
    }
    for needle, bad in cases.items():
        p = tmp_path / f"bad_{needle.split()[0]}.json"
        p.write_text(json.dumps(bad))
        with pytest.raises(ValueError, match=needle):
            S.load(p)
        with pytest.raises(ValueError, match=str(p)):
            S.load(p)
    (tmp_path / "broken.json").write_text("{not json")
    with pytest.raises(ValueError, match="not JSON"):
        S.load(tmp_path / "broken.json")
    with pytest.raises(FileNotFoundError, match="optimise"):
        S.load(tmp_path / "missing.json")
