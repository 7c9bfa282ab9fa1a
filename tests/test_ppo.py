"""PPO trainer: config validation, schedules, GAE, loss parity with brax, rollout semantics, learning, resume.

Runs on the toy environment (mjx_biped.ppo.toy_env) with small networks so that it fits a 2-core CPU budget;
the multi-device test is in test_ppo_multidevice.py.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from brax.training import types as brax_types
from brax.training.acme import running_statistics, specs
from brax.training.agents.ppo import losses as brax_losses

from mjx_biped import config_tree
from mjx_biped.ppo import configs, losses, networks, rollout, schedules, trainer
from mjx_biped.ppo.configs import ConfigError, Schedule, make_config
from mjx_biped.ppo.toy_env import ToyEnv, ToyEnvConfig

ROOT = Path(__file__).resolve().parent.parent
# trainer.build: one compilation per program for the session (conftest.py)
pytestmark = pytest.mark.usefixtures("shared_trainers")


def small_cfg(name="config1", net_extra=None, **ppo):
    kw = dict(total_env_steps=16 * 8 * 6, num_envs=16, unroll_length=8, minibatch_size=32, num_epochs=2)
    kw.update(ppo)
    net = dict(policy_hidden=(32, 32), value_hidden=(32, 32)) if name in ("config1",) else \
        dict(lstm_size=8, policy_hidden=(16,), value_hidden=(16,))
    net.update(net_extra or {})
    return make_config(name, env="toy", ppo_overrides=kw, network_overrides=net)


# ------------------------------------------------------------------------------------------ validation
@pytest.mark.parametrize("kwargs, match", [
    (dict(name="config9"), "unknown configuration"),
    (dict(preset="tpu"), "unknown preset"),
    (dict(ppo_overrides=dict(num_envs=4, unroll_length=8, minibatch_size=64)), "larger than the batch"),
    (dict(ppo_overrides=dict(num_envs=4, unroll_length=8, minibatch_size=24)), "does not divide"),
    (dict(name="config2", ppo_overrides=dict(num_envs=8, unroll_length=8, minibatch_size=4)), "multiple of"),
    (dict(ppo_overrides=dict(clip_epsilon=1.5)), "clip_epsilon"),
    (dict(ppo_overrides=dict(bogus=1)), "unknown PPO option"),
    (dict(ppo_overrides=dict(learning_rate=Schedule(3e-4, None, "linear"))), "needs an end"),
    (dict(ppo_overrides=dict(learning_rate=Schedule(3e-4, 1e-4, "cosine"))), "unknown schedule kind"),
    (dict(network_overrides=dict(action_distribution="beta")), "unknown action distribution"),
    (dict(name="config2", network_overrides=dict(sequence_unroll=0)), "sequence_unroll must be an integer >= 1, got 0"),
    (dict(name="config2", network_overrides=dict(sequence_unroll=2.5)), "sequence_unroll must be an integer"),
])
def test_bad_configs_fail_with_clear_message(kwargs, match):
    kwargs = dict(kwargs)
    name = kwargs.pop("name", "config1")
    with pytest.raises(ConfigError, match=match):
        cfg = make_config(name, env="toy", **kwargs)
        configs.validate(cfg)


def test_validation_happens_before_compilation(monkeypatch):
    """trainer.build must reject a bad config before it traces or compiles anything."""
    def no_jit(*a, **k):
        raise AssertionError("jax.jit called before validation")
    monkeypatch.setattr(jax, "jit", no_jit)
    cfg = make_config("config1", env="toy", ppo_overrides=dict(num_envs=4, unroll_length=4, minibatch_size=32))
    with pytest.raises(ConfigError, match="larger than the batch"):
        trainer.build(cfg)
    cfg = make_config("config1", env="toy", ppo_overrides=dict(num_envs=6, unroll_length=4, minibatch_size=4))
    with pytest.raises(ConfigError, match="not divisible by the 4 local devices"):
        trainer.build(cfg, devices=[jax.devices()[0]] * 4)
    cfg = make_config("config1", env="toy", env_overrides={"no_such_field": 1})
    with pytest.raises(ConfigError, match="no_such_field"):
        trainer.build(cfg)


def test_presets_and_ablations_resolve():
    for name, (net, over, _) in configs.CONFIGS.items():
        cfg = make_config(name, preset="gpu")
        configs.validate(cfg)
        assert cfg.network == net and cfg.env_overrides == over
    assert configs.CONFIGS["config1"][0].policy_hidden == (256, 256)
    assert configs.CONFIGS["config2"][0].lstm_size == 64 and configs.CONFIGS["config3"][0].lstm_size == 256
    assert configs.CONFIGS["decay025"][1] == {"reward.imitation_decay_alpha": 0.25}
    assert configs.CONFIGS["decay05"][1] == {"reward.imitation_decay_alpha": 0.5}
    # the toy environment takes the same configurations, stored as its own (flat) fields
    assert make_config("decay025", env="toy").env_overrides == {"imitation_decay_alpha": 0.25}
    gpu = make_config("config1", preset="gpu").ppo
    assert gpu.total_env_steps == 15_000_000 and gpu.num_updates * gpu.samples_per_update >= 15_000_000
    paper = make_config("config1", preset="gpu-paper").ppo
    # the paper's minibatch: the same number of gradient steps as 5 epochs x 32 minibatches x 1831 updates
    assert paper.minibatch_size == 256
    assert paper.num_epochs * paper.total_env_steps // paper.minibatch_size == 5 * 15_000_000 // 256
    d = make_config("config3", preset="cpu-smoke").to_dict()
    assert configs.TrainConfig.from_dict(json.loads(json.dumps(d))) == make_config("config3", preset="cpu-smoke")


# ------------------------------------------------------------------------------------------- schedules
def test_schedules():
    lin = Schedule(3e-4, 1e-4, "linear")
    np.testing.assert_allclose([float(schedules.value(lin, p)) for p in (0, 0.5, 1, 2)],
                               [3e-4, 2e-4, 1e-4, 1e-4], rtol=1e-6)
    floor = Schedule(3e-4, 1e-4, "linear_floor")
    np.testing.assert_allclose([float(schedules.value(floor, p)) for p in (0, 0.5, 0.9)],
                               [3e-4, 1.5e-4, 1e-4], rtol=1e-6)
    np.testing.assert_allclose(float(schedules.value(Schedule(1e-3, 1e-4), 0.25)), 1e-3 - 0.25 * 9e-4, rtol=1e-6)
    assert float(schedules.value(Schedule(0.2, None, "constant"), 0.7)) == pytest.approx(0.2)


# ------------------------------------------------------------------------------------------------- GAE
def reference_gae(r, v, v_boot, done, trunc, gamma, lam):
    """Textbook GAE per environment, with brax's truncation rule (a truncated step carries no advantage and
    the step before it bootstraps from the value of the truncated step's observation)."""
    T, B = r.shape
    adv = np.zeros((T, B))
    for b in range(B):
        a = 0.0
        for t in reversed(range(T)):
            v_next = v_boot[b] if t == T - 1 else v[t + 1, b]
            if trunc[t, b]:
                a = 0.0
            else:
                term = done[t, b]
                delta = r[t, b] + gamma * (1 - term) * v_next - v[t, b]
                a = delta + gamma * lam * (1 - term) * a
            adv[t, b] = a
    return adv


def test_gae_matches_textbook_reference():
    rng = np.random.default_rng(0)
    T, B = 12, 5
    r = rng.normal(size=(T, B)).astype(np.float32)
    v = rng.normal(size=(T, B)).astype(np.float32)
    vb = rng.normal(size=B).astype(np.float32)
    done = (rng.random((T, B)) < 0.2).astype(np.float32)
    trunc = done * (rng.random((T, B)) < 0.5)
    vs, adv = losses.compute_advantages(jnp.asarray(r), jnp.asarray(v), jnp.asarray(vb), jnp.asarray(1 - done),
                                        jnp.asarray(trunc), gamma=0.99, lam=0.95, mode="gae")
    ref = reference_gae(r, v, vb, done, trunc, 0.99, 0.95)
    np.testing.assert_allclose(np.asarray(adv), ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(vs), ref + v, rtol=1e-5, atol=1e-5)
    # lambda = 1 without dones: the advantage is the discounted return minus the value
    vs1, adv1 = losses.compute_advantages(jnp.asarray(r), jnp.asarray(v), jnp.asarray(vb), jnp.ones((T, B)),
                                          jnp.zeros((T, B)), gamma=0.9, lam=1.0, mode="gae")
    ret = np.zeros((T, B))
    acc = vb.copy()
    for t in reversed(range(T)):
        acc = r[t] + 0.9 * acc
        ret[t] = acc
    np.testing.assert_allclose(np.asarray(vs1), ret, rtol=1e-5, atol=1e-5)


# ------------------------------------------------------------------------------------- loss parity with brax
def test_loss_equals_brax_compute_ppo_loss():
    """Configuration 1 (MLP, brax's own network factory), no schedules: our PPO loss, with the advantage in
    brax's form and the whole batch as one minibatch, equals brax.training.agents.ppo.losses.compute_ppo_loss
    on the same batch, parameters and normaliser; so do its gradients."""
    obs_size, act_size, B, T = 9, 3, 6, 10
    cfg = dataclasses.replace(configs.MLP_256, policy_hidden=(64, 64), value_hidden=(64, 64))
    nets, brax_nets = networks.make_mlp(cfg, obs_size, act_size, normalize_observations=True)
    key = jax.random.PRNGKey(3)
    k1, k2, k3, k4, k5, k6 = jax.random.split(key, 6)
    params = nets.init(k1)
    # other (perturbed) parameters made the data: ratios away from 1, clipping active
    leaves, tdef = jax.tree.flatten(params)
    noise = jax.random.split(k2, len(leaves))
    behaviour = jax.tree.unflatten(tdef, [x + 0.2 * jax.random.normal(k, x.shape) for x, k in zip(leaves, noise)])
    norm = running_statistics.init_state(specs.Array((obs_size,), jnp.dtype("float32")))
    norm = running_statistics.update(norm, 2.0 + 3.0 * jax.random.normal(k3, (64, obs_size)))

    obs_all = jax.random.normal(k4, (B, T + 1, obs_size)) * 2.0
    obs, next_obs = obs_all[:, :-1], obs_all[:, 1:]
    dp_b = brax_nets.policy_network.apply(norm, behaviour["policy"], obs)
    raw = dp_b[0] + dp_b[1] * jax.random.normal(k5, dp_b[0].shape) * 1.5
    log_prob_b = nets.distribution.log_prob(dp_b, raw)
    reward = jax.random.normal(k6, (B, T))
    done = (jax.random.uniform(jax.random.fold_in(key, 1), (B, T)) < 0.15).astype(jnp.float32)
    trunc = done * (jax.random.uniform(jax.random.fold_in(key, 2), (B, T)) < 0.5)
    data = brax_types.Transition(
        observation=obs, action=jnp.clip(raw, -1, 1), reward=reward, discount=1.0 - done,
        next_observation=next_obs,
        extras={"state_extras": {"truncation": trunc},
                "policy_extras": {"raw_action": raw, "log_prob": log_prob_b, "distribution_params": dp_b}})
    hp = dict(entropy_cost=1e-3, discounting=0.99, gae_lambda=0.95, clipping_epsilon=0.15,
              normalize_advantage=True, vf_coefficient=1.0, reward_scaling=1.0)

    def brax_loss(prm):
        bp = brax_losses.PPONetworkParams(policy=prm["policy"], value=prm["value"])
        return brax_losses.compute_ppo_loss(bp, norm, data, jax.random.PRNGKey(0), brax_nets, **hp)

    def our_loss(prm):
        tm = lambda x: jnp.swapaxes(x, 0, 1)    # [B, T] -> [T, B]
        values = nets.sequence(norm, prm, (), tm(obs), None)[1]
        boot = nets.step(norm, prm, (), next_obs[:, -1], None)[2]
        vs, adv = losses.compute_advantages(tm(reward), values, boot, tm(1.0 - done), tm(trunc),
                                            gamma=0.99, lam=0.95, mode="brax")
        batch = losses.Batch(obs=tm(obs), raw_action=tm(raw), log_prob=tm(log_prob_b), advantage=adv,
                             value_target=vs, reset=jnp.zeros((T, B)))
        return losses.ppo_loss(prm, norm, batch, (), jax.random.PRNGKey(0), nets=nets, clip_epsilon=0.15,
                               entropy_coef=1e-3, vf_coef=1.0, normalize_advantage=True)

    (lb, mb), gb = jax.jit(jax.value_and_grad(brax_loss, has_aux=True))(params)
    (lo, mo), go = jax.jit(jax.value_and_grad(our_loss, has_aux=True))(params)
    assert abs(float(mb["policy_loss"])) > 1e-3 and float(mo["clip_fraction"]) > 0.05  # not a trivial batch
    for k in ("policy_loss", "v_loss", "entropy_loss", "total_loss"):
        np.testing.assert_allclose(float(mo[k]), float(mb[k]), rtol=1e-5, atol=1e-7, err_msg=k)
    np.testing.assert_allclose(float(lo), float(lb), rtol=1e-5)
    for a, b in zip(jax.tree.leaves(go), jax.tree.leaves(gb)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-6)


# --------------------------------------------------------------------------------------------- rollout
class ProgressEnv(ToyEnv):
    """The toy env that also reports the progress it was given and its commanded speed."""

    def step(self, state, action):
        s = super().step(state, action)
        return s.replace(metrics={**s.metrics, "progress_seen": state.info["progress"],
                                  "v_ref_seen": state.info["v_ref"]})

    def reset(self, rng):
        s = super().reset(rng)
        return s.replace(metrics={**s.metrics, "progress_seen": jnp.float32(0), "v_ref_seen": jnp.float32(0)})


@pytest.mark.parametrize("name, dist", [("config1", "clipped_normal"), ("config2", "clipped_normal"),
                                        ("config1", "tanh_normal")])
def test_rollout_progress_resets_and_logprob_consistency(name, dist):
    """One rollout longer than an episode: progress written per step, truncation exactly at the episode length,
    fresh reset states after an episode ends, and the training-time forward pass (whole-sequence for the LSTM,
    carry reset at episode starts) reproduces the behaviour log-probabilities and values."""
    env = ProgressEnv(ToyEnvConfig(episode_length=5))
    cfg = small_cfg(name, net_extra=dict(action_distribution=dist))
    nets = networks.make_actor_critic(cfg.network, env.observation_size, env.action_size)
    w = rollout.wrap_for_training(env, 5)
    N, T, total = 8, 13, 1000
    params = nets.init(jax.random.PRNGKey(0))
    norm = running_statistics.init_state(specs.Array((env.observation_size,), jnp.dtype("float32")))
    state = w.reset(jax.random.split(jax.random.PRNGKey(1), N))
    reset_state = w.reset(jax.random.split(jax.random.PRNGKey(2), N))
    fn = jax.jit(lambda st, rs, c: rollout.unroll(w, nets, norm, params, st, rs, c, jax.random.PRNGKey(4),
                                                  jnp.float32(0.25), jnp.float32(N / total), T))
    state2, carry, carry0, data, stats = fn(state, reset_state, nets.initial_carry(N))
    # progress fed before each step: 0.25 + t N / total
    # (checked through the env's own record of info["progress"], summed over the rollout)
    expect = sum(0.25 + t * N / total for t in range(T)) * N
    np.testing.assert_allclose(float(jnp.sum(stats.step_metrics["progress_seen"])), expect, rtol=1e-5)
    # truncation at 5 steps for every env that did not fall; the step after a done is an episode start
    done = 1 - np.asarray(data.discount)
    trunc = np.asarray(data.truncation)
    assert trunc.sum() > 0
    steps_in_ep = np.zeros(N)
    for t in range(T):
        steps_in_ep += 1
        assert np.all(trunc[t][steps_in_ep < 5] == 0)
        assert np.all(done[t][steps_in_ep == 5] == 1)
        if t + 1 < T:
            np.testing.assert_array_equal(np.asarray(data.reset[t + 1]), done[t])
        steps_in_ep[done[t] == 1] = 0
    # the episode after a reset is the fresh reset state's: its commanded speed
    v_seen = np.asarray(jnp.sum(stats.step_metrics["v_ref_seen"]))
    assert v_seen > 0
    first_done = np.argmax(done, axis=0)
    e = int(np.argmax(done.any(0)))
    # the state right after the first done of env e is reset_state[e]
    np.testing.assert_allclose(np.asarray(data.obs[first_done[e] + 1, e]), np.asarray(reset_state.obs[e]))
    # training-time forward pass == behaviour
    dp, values = nets.sequence(norm, params, carry0, data.obs, data.reset)
    np.testing.assert_allclose(np.asarray(nets.distribution.log_prob(dp, data.raw_action)),
                               np.asarray(data.log_prob), rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(np.asarray(values), np.asarray(data.value), rtol=1e-4, atol=1e-5)
    if name == "config2":
        # without the resets the recurrent pass differs (the carry does matter)
        _, values_no_reset = nets.sequence(norm, params, carry0, data.obs, jnp.zeros_like(data.reset))
        assert np.max(np.abs(np.asarray(values_no_reset) - np.asarray(data.value))) > 1e-4
    # raw Gaussian samples leave [-1, 1]; the env gets them clipped (clipped_normal) or squashed (tanh_normal)
    assert np.abs(np.asarray(data.raw_action)).max() > 1.0
    a = np.asarray(nets.distribution.postprocess(data.raw_action))
    assert np.abs(a).max() <= 1.0
    expect_a = np.clip(np.asarray(data.raw_action), -1, 1) if dist == "clipped_normal" else \
        np.tanh(np.asarray(data.raw_action))
    np.testing.assert_allclose(a, expect_a, rtol=1e-6)


@pytest.mark.parametrize("sequence_unroll", [1, 4])
def test_lstm_truncated_backprop_equals_an_explicit_loop_of_steps(sequence_unroll):
    """The training-time pass over a segment (``nets.sequence``: the two cells' gates computed together and
    scanned, the heads on all steps, the carry zeroed where an episode starts) has the values and the gradient
    of an explicit Python loop of one-step calls (``nets.step``: flax's LSTM cell) from the same initial carry -
    including a reset inside the segment; unrolling the scan (4 steps per iteration of 6) changes nothing."""
    cfg = small_cfg("config2", net_extra=dict(sequence_unroll=sequence_unroll))
    nets = networks.make_actor_critic(cfg.network, 9, 2)
    params = nets.init(jax.random.PRNGKey(0))
    norm = running_statistics.init_state(specs.Array((9,), jnp.dtype("float32")))
    T, B = 6, 4
    k1, k2 = jax.random.split(jax.random.PRNGKey(1))
    obs = jax.random.normal(k1, (T, B, 9))
    reset = jnp.zeros((T, B)).at[3, 1].set(1.0).at[4, 2].set(1.0)       # episodes start inside the segment
    carry0 = jax.tree.map(lambda x: jax.random.normal(k2, x.shape), nets.initial_carry(B))   # a non-zero carry

    def objective(out):
        dp, v = out
        return sum(jnp.sum(jnp.sin(x)) for x in jax.tree.leaves(dp)) + jnp.sum(v ** 2)

    def by_sequence(params):
        return objective(nets.sequence(norm, params, carry0, obs, reset))

    def by_loop(params):
        c, dps, vs = carry0, [], []
        for t in range(T):
            c, dp, v = nets.step(norm, params, c, obs[t], reset[t])
            dps.append(dp)
            vs.append(v)
        return objective((jax.tree.map(lambda *x: jnp.stack(x), *dps), jnp.stack(vs)))

    (fs, gs), (fl, gl) = jax.value_and_grad(by_sequence)(params), jax.value_and_grad(by_loop)(params)
    assert float(fs) == pytest.approx(float(fl), rel=1e-5)
    for a, b in zip(jax.tree.leaves(gs), jax.tree.leaves(gl)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-6)
    # the initial carry and the in-segment resets matter (the comparison above could fail)
    zero = jax.tree.map(jnp.zeros_like, carry0)
    assert abs(float(objective(nets.sequence(norm, params, zero, obs, reset))) - float(fs)) > 1e-4
    assert abs(float(objective(nets.sequence(norm, params, carry0, obs, jnp.zeros_like(reset)))) - float(fs)) > 1e-4
    # the setting reaches the scan over time (the values above are equal either way)
    jaxpr = jax.make_jaxpr(lambda p: nets.sequence(norm, p, carry0, obs, reset))(params)
    unrolls = [e.params["unroll"] for e in jaxpr.jaxpr.eqns if e.primitive.name == "scan"]
    assert unrolls == [sequence_unroll], unrolls


# --------------------------------------------------------------------------------- learning and resume
@pytest.fixture(scope="module")
def learned():
    cfg = make_config("config1", env="toy", network_overrides=dict(policy_hidden=(64, 64), value_hidden=(64, 64)),
                      ppo_overrides=dict(total_env_steps=64 * 20 * 30, num_envs=64, unroll_length=20,
                                         minibatch_size=320))
    t = time.perf_counter()
    _, ts, hist = trainer.train(cfg, None, progress_line=False)
    return cfg, ts, hist, time.perf_counter() - t


def test_training_improves_the_toy_task(learned):
    cfg, ts, hist, wall = learned
    first = np.mean([h["episode/reward"] for h in hist[:2]])
    last = np.mean([h["episode/reward"] for h in hist[-5:]])
    assert last > first + 30.0, (first, last)
    assert hist[-1]["episode/length"] > 2 * hist[0]["episode/length"]
    assert int(ts.update) == cfg.ppo.num_updates == len(hist)
    # schedules: learning rate and entropy coefficient reach their end values at progress 1
    assert hist[-1]["learning_rate"] == pytest.approx(1e-4, rel=1e-5)
    assert hist[-1]["entropy_coef"] == pytest.approx(1e-4, rel=1e-5)
    assert hist[0]["learning_rate"] == pytest.approx(3e-4 - 2e-4 / cfg.ppo.num_updates, rel=1e-5)
    assert all(h["sgd_steps"] == cfg.ppo.num_epochs * 4 for h in hist)  # 1280 / 320 = 4 minibatches


def test_kl_early_stop_keeps_the_parameters_of_the_last_allowed_step():
    """target_kl tiny: the first minibatch (policy == behaviour, KL 0) updates, every later one is refused, so
    one update equals one SGD step; with target_kl None all minibatches run."""
    base = small_cfg("config1", total_env_steps=16 * 8, num_epochs=2)
    stopped = dataclasses.replace(base, ppo=dataclasses.replace(base.ppo, target_kl=1e-12))
    free = dataclasses.replace(base, ppo=dataclasses.replace(base.ppo, target_kl=None))
    _, ts_s, h_s = trainer.train(stopped, None, progress_line=False)
    _, ts_f, h_f = trainer.train(free, None, progress_line=False)
    assert h_s[0]["sgd_steps"] == 1.0 and h_s[0]["kl_stopped"] == 1.0
    assert h_f[0]["sgd_steps"] == 2 * 4 and h_f[0]["kl_stopped"] == 0.0      # 128 / 32 = 4 minibatches x 2
    adam_counts = [int(x.count) for x in jax.tree.leaves(ts_s.opt_state.inner_state,
                   is_leaf=lambda x: isinstance(x, optax.ScaleByAdamState)) if isinstance(x, optax.ScaleByAdamState)]
    assert adam_counts == [1]                                              # Adam's step counter: one step
    init = trainer.initial_state(trainer.build(stopped))
    moved = lambda ts: max(float(np.max(np.abs(a - b))) for a, b in
                           zip(jax.tree.leaves(ts.params), jax.tree.leaves(init.params)))
    assert 0.0 < moved(ts_s) < moved(ts_f)


def test_epochs_after_the_kl_stop_are_skipped_without_changing_the_training(monkeypatch):
    """The epochs after the KL stop skipped (one cond per epoch) or computed and discarded (selects): the same
    parameters, optimizer state and SGD step counts, bit for bit, over updates that stop in their first epoch."""
    cfg = small_cfg("config1", total_env_steps=16 * 8 * 3, num_epochs=3)
    cfg = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, target_kl=1e-12))
    runs = {}
    for skip in (True, False):      # devices given: a new build (and trace), not the session's shared one
        monkeypatch.setattr(trainer, "SKIP_STOPPED_EPOCHS", skip)
        _, ts, hist = trainer.train(cfg, None, progress_line=False, trainer=trainer.build(cfg, devices=jax.devices()))
        runs[skip] = (ts, hist)
    (ts_a, h_a), (ts_b, h_b) = runs[True], runs[False]
    assert [h["sgd_steps"] for h in h_a] == [h["sgd_steps"] for h in h_b] == [1.0] * 3
    for a, b in zip(jax.tree.leaves((ts_a.params, ts_a.opt_state)), jax.tree.leaves((ts_b.params, ts_b.opt_state))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert all(np.isfinite(h["total_loss"]) and np.isfinite(h["approx_kl"]) for h in h_a)
    # a population: epochs are skipped once every member has stopped; the same states as computing them
    pop = {}
    for skip in (True, False):
        monkeypatch.setattr(trainer, "SKIP_STOPPED_EPOCHS", skip)
        _, ts, hist = trainer.train(cfg, None, progress_line=False, trainer=trainer.build(cfg, devices=jax.devices(), members=2),
                                    seeds=(0, 1))
        pop[skip] = ts
    for a, b in zip(jax.tree.leaves((pop[True].params, pop[True].opt_state)),
                    jax.tree.leaves((pop[False].params, pop[False].opt_state))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for a, b in zip(jax.tree.leaves(trainer.member(pop[True], 0).params), jax.tree.leaves(ts_a.params)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=2e-4, atol=2e-5)   # member 0 = seed 0's run


@pytest.mark.parametrize("name", ["config1", "config2"])
def test_resume_equals_uninterrupted(tmp_path, name):
    """N + M updates == N updates, checkpoint, resume from disk into a fresh initial state, M updates; for the
    MLP and the LSTM (whose environment state and hidden carry are checkpointed with the run).
    (One trainer is built and compiled once; train.py --resume is exercised separately by the CLI test.)"""
    cfg = dataclasses.replace(small_cfg(name), checkpoint_every_updates=0)
    tr = trainer.build(cfg)
    N, M = 2, 2
    _, ts_full, hist_full = trainer.train(cfg, tmp_path / "full", num_updates=N + M, progress_line=False,
                                          trainer=tr)
    trainer.train(cfg, tmp_path / "split", num_updates=N, progress_line=False, trainer=tr)
    saved = configs.TrainConfig.from_dict(json.loads((tmp_path / "split" / "config.json").read_text()))
    assert saved == cfg
    _, ts_res, hist_res = trainer.train(saved, tmp_path / "split", resume=True, num_updates=N + M,
                                        progress_line=False, trainer=tr)
    assert int(ts_res.update) == N + M
    for a, b in zip(jax.tree.leaves((ts_full.params, ts_full.opt_state, ts_full.normalizer, ts_full.key)),
                    jax.tree.leaves((ts_res.params, ts_res.opt_state, ts_res.normalizer, ts_res.key))):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)
    for k in ("learning_rate", "entropy_coef", "episode/reward", "total_loss"):
        np.testing.assert_allclose([h[k] for h in hist_full[N:]], [h[k] for h in hist_res], rtol=1e-5, atol=1e-6)
    # the split run's CSV holds all N + M updates once
    rows = (tmp_path / "split" / "metrics.csv").read_text().strip().splitlines()
    assert [int(r.split(",")[0]) for r in rows[1:]] == list(range(1, N + M + 1))


class PoisonedEnv(ToyEnv):
    """The toy env whose reward turns NaN once training progress passes 0.5 (a NaN on purpose)."""

    def step(self, state, action):
        s = super().step(state, action)
        return s.replace(reward=jnp.where(state.info["progress"] > 0.5, jnp.nan, s.reward))


def test_a_non_finite_update_is_not_applied_and_stops_the_run_by_name(tmp_path):
    cfg = dataclasses.replace(small_cfg("config1"), checkpoint_every_updates=1)      # 6 updates
    with pytest.raises(trainer.NonFiniteError, match=r"update (4|5): non-finite loss.*update (3|4)\) is kept"):
        trainer.train(cfg, tmp_path / "run", env=PoisonedEnv(), progress_line=False)
    steps = sorted(int(p.name) for p in (tmp_path / "run" / "checkpoints").iterdir() if p.name.isdigit())
    rows = (tmp_path / "run" / "metrics.csv").read_text().strip().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in rows] == list(range(1, steps[-1] + 1))   # rows up to the last good one
    # every checkpoint written is finite
    from mjx_biped.ppo.policy import load_policy
    pol = load_policy(tmp_path / "run")
    assert all(np.isfinite(np.asarray(x)).all() for x in jax.tree.leaves(pol.params))


def test_sigterm_checkpoints_the_last_update_and_resume_continues(tmp_path):
    """SIGTERM during training: the update running finishes, is checkpointed, the run stops with Interrupted;
    --resume continues from it (an uninterrupted run's parameters)."""
    import os
    import signal
    cfg = dataclasses.replace(small_cfg("config1"), checkpoint_every_updates=0)
    tr = trainer.build(cfg)
    sent = []

    def log(line):              # the progress line of update 2 sends the signal (between updates, as a user would)
        if "update 2/" in line and not sent:
            sent.append(os.kill(os.getpid(), signal.SIGTERM))
    with pytest.raises(trainer.Interrupted, match="SIGTERM at update 2: checkpoint of update 2 written"):
        trainer.train(cfg, tmp_path / "run", trainer=tr, log=log)
    assert sorted(p.name for p in (tmp_path / "run" / "checkpoints").iterdir() if p.name.isdigit()) == ["2"]
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL           # the handler is restored
    _, ts_res, _ = trainer.train(cfg, tmp_path / "run", resume=True, trainer=tr, progress_line=False)
    _, ts_full, _ = trainer.train(cfg, None, trainer=tr, progress_line=False)
    for a, b in zip(jax.tree.leaves(ts_full.params), jax.tree.leaves(ts_res.params)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)


def test_lstm_config_trains_and_checkpoints(tmp_path):
    cfg = dataclasses.replace(small_cfg("config2", minibatch_size=32), checkpoint_every_updates=1)
    tr, ts, hist = trainer.train(cfg, tmp_path / "run", num_updates=2, progress_line=False)
    assert len(hist) == 2 and all(np.isfinite(h["total_loss"]) for h in hist)
    assert (tmp_path / "run" / "checkpoints" / "2").is_dir()
    assert ts.carry["policy"][0].shape == (16, 8)
    # the evaluation loader rebuilds the policy from the checkpoint alone and acts like the trained state
    from mjx_biped.ppo.policy import load_policy
    pol = load_policy(tmp_path / "run")
    assert pol.step == 2 and pol.config == cfg
    obs = jax.random.normal(jax.random.PRNGKey(5), (16, 9))
    reset = jnp.zeros(16)
    from mjx_biped.ppo.networks import make_inference_fn
    act = make_inference_fn(pol.nets, deterministic=True)          # what the evaluation acts with
    _, a_loaded = act(pol.normalizer, pol.params, ts.carry, obs, reset)
    _, dp, _ = tr.nets.step(ts.normalizer, ts.params, ts.carry, obs, reset)
    np.testing.assert_allclose(np.asarray(a_loaded), np.asarray(tr.nets.distribution.mode(dp)), atol=1e-6)
    assert np.abs(np.asarray(a_loaded)).max() <= 1.0
    from mjx_biped.ppo.policy import export_policy
    export_policy(tmp_path / "run", tmp_path / "exported")
    exported = load_policy(tmp_path / "exported")
    _, a_exported = act(exported.normalizer, exported.params, ts.carry, obs, reset)
    np.testing.assert_allclose(np.asarray(a_exported), np.asarray(a_loaded), atol=0)
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["seed"] == 0 and "jax" in run["versions"] and run["devices"] and run["config"]["name"] == "config2"
    assert run["device_kinds"] == ["cpu"] and run["host_cpu"]["cores_available"] >= 1   # timings name the host
    assert list((tmp_path / "run" / "tb").glob("events.out.tfevents.*"))


# ------------------------------------------------------------------------------------------------- CLI
def run_cli(*args, timeout=300):
    return subprocess.run([sys.executable, str(ROOT / "train.py"), *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def test_cli_rejects_bad_flags_quickly(tmp_path):
    t = time.perf_counter()
    r = run_cli("--config", "config7", "--run-dir", str(tmp_path / "x"))
    assert r.returncode == 2 and "unknown configuration 'config7'" in r.stderr
    r = run_cli("--env", "toy", "--num-envs", "4", "--unroll-length", "4", "--minibatch-size", "64",
                "--run-dir", str(tmp_path / "x"))
    assert r.returncode == 2 and "larger than the batch" in r.stderr
    r = run_cli("--env", "toy", "--env-override", "no_field=1", "--run-dir", str(tmp_path / "x"))
    assert r.returncode == 2 and "no_field" in r.stderr
    assert not (tmp_path / "x").exists()
    assert time.perf_counter() - t < 60


def test_train_flag_table_names_real_fields_and_reaches_the_config():
    """Every field flag of train.py sets the TrainConfig field its table names; --resume refuses all of them
    but --log-every."""
    import train as train_cli
    section = {"ppo": configs.PPOConfig, "network": configs.NetworkConfig, "run": configs.TrainConfig}
    argv, want = [], {}
    for flag, sec, field, type_, _, _ in train_cli.FIELD_FLAGS:
        assert field in {f.name for f in dataclasses.fields(section[sec])}, flag
        value = {"--action-distribution": "tanh_normal", "--episode-length": 50}.get(flag, type_(7))
        argv += [flag, str(value)]
        want[(sec, field)] = value
    _, args = train_cli.parse_args(argv)
    cfg, _ = train_cli.build_config(args, "cpu")
    for (sec, field), value in want.items():
        assert getattr(cfg if sec == "run" else getattr(cfg, sec), field) == value, field
    _, args = train_cli.parse_args(["--resume", "r", *argv, "--env-override", "rsi=false"])
    refused = train_cli._fixed_on_resume(args)
    assert "--log-every" not in refused and "--env-override" in refused
    assert set(refused) == {f for f, *_, ok in train_cli.FIELD_FLAGS if not ok} | {"--env-override"}


def test_cli_compile_cache(tmp_path):
    """--compile-cache DIR: a file is refused before anything compiles; a directory fills with compiled
    executables and run.json names it (a subprocess: the cache is process-wide JAX state)."""
    f = tmp_path / "afile"
    f.write_text("x")
    r = run_cli("--env", "toy", "--compile-cache", str(f), "--run-dir", str(tmp_path / "x"))
    assert r.returncode == 2 and "is a file; expected a directory" in r.stderr
    cache, d = tmp_path / "cache", tmp_path / "run"
    r = run_cli("--env", "toy", "--num-envs", "8", "--unroll-length", "4", "--minibatch-size", "16", "--epochs", "1",
                "--total-steps", "64", "--compile-cache", str(cache), "--run-dir", str(d))
    assert r.returncode == 0, r.stderr[-2000:]
    assert any(cache.iterdir())
    assert json.loads((d / "run.json").read_text())["compilation_cache_dir"] == str(cache)


def test_cli_trains_and_resumes_toy(tmp_path, capsys, monkeypatch):
    """train.py's main() in this process (the subprocess path is covered by the bad-flag test)."""
    sys.path.insert(0, str(ROOT))
    import train as train_cli
    d = tmp_path / "cli"
    common = ["--num-envs", "8", "--unroll-length", "4", "--minibatch-size", "16", "--epochs", "1",
              "--total-steps", "96"]
    assert train_cli.main(["--config", "config1", "--env", "toy", *common, "--run-dir", str(d),
                           "--max-updates", "2"]) == 0
    out = capsys.readouterr().out
    assert "steps/s" in out and "ETA" in out and "speed err" in out and "ep len" in out and "ep reward" in out
    assert train_cli.main(["--resume", str(d), "--seed", "1"]) == 2
    assert "cannot change it: --seed" in capsys.readouterr().err
    assert train_cli.main(["--resume", str(d)]) == 0
    assert "resumed from" in capsys.readouterr().out
    rows = (d / "metrics.csv").read_text().strip().splitlines()
    assert len(rows) == 1 + 3  # 96 / 32 = 3 updates
    assert sorted(p.name for p in (d / "checkpoints").iterdir())[-1] == "3"
    for f in ("config.json", "run.json", "run_resumed.json", "summary.json"):
        assert (d / f).is_file(), f


def test_auto_preset_is_the_imitating_recipe_on_a_gpu():
    """--preset auto: gpu-human (minibatch 256, 2-step unrolls, its reward changes) on a GPU backend, cpu-smoke
    otherwise; 'cpu' is the CPU recipe at the paper's weights. The preset's environment overrides come first,
    then the configuration's own, the run's and the variant's, and only for the biped."""
    sys.path.insert(0, str(ROOT))
    import train as train_cli
    args = train_cli.parse_args(["--config", "config1"])[1]
    on_gpu, preset = train_cli.build_config(args, "gpu")
    assert preset == "gpu-human" and on_gpu == make_config("config1", preset="gpu-human")
    assert (on_gpu.ppo.num_envs, on_gpu.ppo.unroll_length, on_gpu.ppo.minibatch_size) == (8192, 2, 256)
    assert on_gpu.ppo.num_updates == 916
    assert on_gpu.env_overrides == {"reward.imitation_pos_weights": [1.25, 1.25, 0.5], "reward.torso_pitch_weight": 0.25,
                                    "reward.speed_weight": 1.0}
    from mjx_biped.ppo.population import env_config
    env = env_config(on_gpu)
    assert env.reward.imitation_pos_weights == (1.25, 1.25, 0.5) and env.reward.torso_pitch_weight == 0.25
    assert env.reward.speed_weight == 1.0
    decay = make_config("decay05", preset="gpu-human").env_overrides      # the configuration's own stays
    assert decay["reward.imitation_decay_alpha"] == 0.5 and decay["reward.torso_pitch_weight"] == 0.25
    none = make_config("config1_torso_none", preset="gpu-human").env_overrides   # its own terms win
    assert none == {"reward.imitation_pos_weights": [1.25, 1.25, 0.5], "reward.torso_pitch_weight": 0.5,
                    "reward.speed_weight": 0.6, "torso_actuation": "none"}
    mine = make_config("config1+reward.torso_pitch_weight=0.0", preset="gpu-human",
                       env_overrides={"reward.imitation_pos_weights": [0.75, 0.75, 0.25]}).env_overrides
    assert mine == {"reward.imitation_pos_weights": [0.75, 0.75, 0.25], "reward.torso_pitch_weight": 0.0,
                    "reward.speed_weight": 1.0}
    assert make_config("config1", preset="gpu-human", env="toy").env_overrides == {}
    for paper_preset in ("gpu-paper", "cpu", "cpu-smoke"):   # the paper's weights, no torso term
        paper_reward = env_config(make_config("config1", preset=paper_preset)).reward
        assert paper_reward.torso_pitch_weight == 0.0 and paper_reward.speed_weight == 0.6
    on_cpu, preset = train_cli.build_config(args, "cpu")
    assert preset == "cpu-smoke" and on_cpu.ppo == make_config("config1", preset="cpu-smoke").ppo
    cpu = make_config("config1", preset="cpu").ppo
    assert (cpu.num_envs, cpu.unroll_length, cpu.minibatch_size, cpu.total_env_steps) == (256, 20, 256, 6_000_000)


@pytest.mark.parametrize("prefix, name, total_env_steps", [
    ("config1_torso_none_gpu_seed", "config1_torso_none", None),
    ("config2_gpu_seed", "config2", 30_000_000),
])
def test_shipped_policies_are_their_named_configuration(prefix, name, total_env_steps):
    """Shipped policies' recorded configuration (environment, network, PPO) is what their named configuration
    with ``gpu-human`` builds now (and the step count their README line gives), so ``train.py --config NAME
    --seeds 0 1 2 [--total-steps N]`` trains their recipe. The torso-"none" ones were trained as a variant
    before ``config1_torso_none`` existed."""
    from mjx_biped.ppo.population import env_config
    named = make_config(name, preset="gpu-human")
    if total_env_steps is not None:
        named = dataclasses.replace(named, ppo=dataclasses.replace(named.ppo, total_env_steps=total_env_steps))
    if name == "config1_torso_none":
        assert env_config(named).torso_actuation == "none"
    dirs = sorted((ROOT / "assets" / "checkpoints").glob(prefix + "*"))
    assert [d.name[-1] for d in dirs] == ["0", "1", "2"], dirs
    for d in dirs:
        rec = json.loads((d / "config.json").read_text())
        shipped = dataclasses.replace(named, env_overrides=rec["env_overrides"])
        assert env_config(shipped) == env_config(named), d
        assert rec["network"] == json.loads(json.dumps(dataclasses.asdict(named.network))), d
        ppo = dataclasses.asdict(named.ppo)
        assert {k: rec["ppo"][k] for k in ppo} == json.loads(json.dumps(ppo)), d


def test_large_cpu_batches_get_the_unrolled_cholesky(monkeypatch, capsys):
    """jaxlib's CPU LAPACK batch split can hang (mjx_solver.lapack_batch_can_hang): train.py then picks the
    unrolled solves for more than CPU_LAPACK_SAFE_BATCH environments per CPU device, says so and records it;
    an explicit choice, a GPU, a small batch, a fixed jax and an env without a solver are left alone."""
    from mjx_biped import mjx_solver
    safe = mjx_solver.CPU_LAPACK_SAFE_BATCH
    assert mjx_solver.lapack_batch_can_hang("cpu", safe + 1, "0.10.2")
    assert not mjx_solver.lapack_batch_can_hang("cpu", safe, "0.10.2")
    assert not mjx_solver.lapack_batch_can_hang("cpu", 8192, "0.11.2")
    assert not mjx_solver.lapack_batch_can_hang("gpu", 8192, "0.10.2")
    sys.path.insert(0, str(ROOT))
    import train as train_cli
    monkeypatch.setattr(mjx_solver, "LAPACK_BATCH_FIXED_IN_JAX", (999,))    # whatever jax this machine has

    def build(*argv, backend="cpu", devices=1):
        return train_cli.build_config(train_cli.parse_args(["--config", "config1", *argv])[1], backend,
                                      num_devices=devices)[0].env_overrides.get("solver.cholesky")

    assert build("--num-envs", str(safe + 1)) == "unrolled"
    assert "solver.cholesky=unrolled" in capsys.readouterr().out
    assert build("--num-envs", str(2 * safe), devices=2) is None          # per device: at the limit
    assert build("--num-envs", str(safe)) is None
    assert build("--num-envs", "4096", backend="gpu") is None
    assert build("--num-envs", "4096", "--env-override", "solver.cholesky=xla") == "xla"
    assert build("--num-envs", "4096", "--env-override", "cholesky=xla") == "xla"        # the flat name
    assert build("--num-envs", "4096", "--env", "toy") is None


# ------------------------------------------------------------------------ presets vs the real env config
@pytest.mark.parametrize("name", list(configs.CONFIGS))
def test_every_preset_sets_real_biped_env_fields(name):
    """Each configuration's environment switches are fields of mjx_biped.env.config.EnvConfig and valid."""
    from mjx_biped.env.config import EnvConfig
    cfg = make_config(name)
    configs.validate(cfg)
    EnvConfig.build(cfg.env_overrides)
    assert all(k in config_tree.paths(EnvConfig) for k in cfg.env_overrides)   # stored as paths
