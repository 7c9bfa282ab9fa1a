"""The registry (MuJoCo Playground's conventions) and the biped inside Brax's own training wrappers and trainer.

The wrapper checks compare against Brax's documented behaviour, not against this project's trainer: VmapWrapper
batches, EpisodeWrapper truncates at its own length and sums episode metrics, AutoResetWrapper restarts a
finished episode from its first state, so the step after a restart must equal the episode's first step, and
EvalWrapper's "reward" metric and episode sums go through the env's step.
"""

import dataclasses
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_biped import envs
from mjx_biped.env.config import EnvConfig

from brax.envs.wrappers import training as brax_wrappers  # noqa: E402  (after mjx_biped: Warp's probe silenced)

BATCH = 2
EPISODE = 3   # control steps: short, so that the AutoResetWrapper restarts within a few steps


def test_registry_defaults_and_overrides():
    assert set(envs.names()) >= {"BipedWalk", "BipedWalkNoisy", "ToyCartPendulum"}
    assert envs.default_config("BipedWalk") == EnvConfig()
    assert envs.default_config("BipedWalkNoisy").terrain.kind == "noisy"
    assert envs.canonical_name("biped") == "BipedWalk" and envs.canonical_name("toy") == "ToyCartPendulum"
    cfg = envs.make_config("BipedWalk", config_overrides={"reward.speed_weight": 0.3})
    assert cfg.reward.speed_weight == 0.3 and cfg.replace({"reward.speed_weight": 0.6}) == EnvConfig()
    assert envs.make_config("BipedWalk", config_overrides={"speed_weight": 0.3}) == cfg     # the flat layout's name
    assert envs.make_config("BipedWalk", cfg, {"terrain": {"noisy_contact": "hfield"}}).terrain.noisy_contact == "hfield"
    with pytest.raises(ValueError, match="no_such_field"):
        envs.make_config("BipedWalk", config_overrides={"no_such_field": 1})
    with pytest.raises(ValueError, match="unknown environment 'Walker'.*BipedWalk"):
        envs.load("Walker")
    toy = envs.load("toy", config_overrides={"episode_length": 7})
    assert envs.episode_steps("toy", toy.config) == 7


def test_brax_ppo_shim_restores_jax():
    had = hasattr(jax, "device_put_replicated")
    with envs.brax_ppo_shim():
        x = jax.device_put_replicated({"a": jnp.arange(3.0)}, jax.local_devices()[:1])
        assert x["a"].shape == (1, 3)
        np.testing.assert_array_equal(np.asarray(x["a"][0]), [0.0, 1.0, 2.0])
    assert hasattr(jax, "device_put_replicated") == had


@pytest.fixture(scope="module")
def biped():
    return envs.load("BipedWalk")


@pytest.fixture(scope="module")
def wrapped(biped):
    """Brax's evaluation stack around the biped, jitted once: ``EvalWrapper`` over ``wrap_for_training``
    (Vmap -> Episode -> AutoReset), as brax's ``ppo.train`` builds its evaluator's environment."""
    env = brax_wrappers.EvalWrapper(brax_wrappers.wrap(biped, episode_length=EPISODE))
    return env, jax.jit(env.reset), jax.jit(env.step)


def test_vmap_and_episode_wrappers(biped, wrapped):
    env, reset, step = wrapped
    s = reset(jax.random.split(jax.random.PRNGKey(0), BATCH))
    assert s.obs.shape == (BATCH, biped.observation_size)
    action = jnp.zeros((BATCH, biped.action_size))
    rewards = []
    for k in range(EPISODE):
        s = step(s, action)
        rewards.append(np.asarray(s.reward))
        assert np.all(np.isfinite(np.asarray(s.obs)))
    # EpisodeWrapper: done and truncated at its own length (the biped's own episode is 3 s), the episode's
    # reward summed in its metrics
    np.testing.assert_array_equal(np.asarray(s.done), 1.0)
    np.testing.assert_array_equal(np.asarray(s.info["steps"]), EPISODE)
    np.testing.assert_allclose(np.asarray(s.info["episode_metrics"]["sum_reward"]), np.sum(rewards, axis=0),
                               rtol=1e-5)
    # EvalWrapper: the "reward" metric it adds survives the env's step, and its episode sums are the rewards'
    np.testing.assert_array_equal(np.asarray(s.metrics["reward"]), rewards[-1])
    np.testing.assert_allclose(np.asarray(s.info["eval_metrics"].episode_metrics["reward"]), np.sum(rewards, axis=0),
                               rtol=1e-5)


def test_auto_reset_replays_the_episode_from_its_first_step(wrapped):
    env, reset, step = wrapped
    s0 = reset(jax.random.split(jax.random.PRNGKey(1), BATCH))
    action = 0.3 * jnp.ones((BATCH, env.action_size))
    first = step(s0, action)
    s = first
    for _ in range(EPISODE - 1):
        s = step(s, action)
    assert np.all(np.asarray(s.done) == 1.0)
    np.testing.assert_array_equal(np.asarray(s.pipeline_state.qpos), np.asarray(s0.pipeline_state.qpos))
    again = step(s, action)   # the restarted episode's first step
    np.testing.assert_array_equal(np.asarray(again.obs), np.asarray(first.obs))
    np.testing.assert_array_equal(np.asarray(again.reward), np.asarray(first.reward))
    for key in ("phase", "time_s", "step", "speed_cmd_mps", "tau_nm", "action_prev", "q_prev"):
        np.testing.assert_array_equal(np.asarray(again.info[key]), np.asarray(first.info[key]), err_msg=key)
    np.testing.assert_array_equal(np.asarray(again.done), 0.0)


def test_brax_ppo_train_runs_on_the_biped(biped):
    """Brax's own PPO (not this project's trainer) for a few thousand steps on the CPU: rewards finite."""
    from brax.training.agents.ppo import train as brax_ppo

    seen = []
    with envs.brax_ppo_shim():   # training metrics only (run_evals=False: no separate evaluator to compile)
        make_policy, params, metrics = brax_ppo.train(
            environment=biped, num_timesteps=2000, episode_length=20, num_envs=4, batch_size=4,
            num_minibatches=2, unroll_length=10, num_updates_per_batch=1, num_evals=1, run_evals=False,
            log_training_metrics=True, training_metrics_steps=1000, seed=0,
            progress_fn=lambda step, m: seen.append((step, {k: float(v) for k, v in m.items()})))
    assert seen[-1][0] >= 2000
    episodes = [m for _, m in seen if "episode/sum_reward" in m]
    assert episodes and all(np.isfinite(list(m.values())).all() for m in episodes)
    assert all(m["episode/length"] > 0 for m in episodes)
    policy = make_policy(params, deterministic=True)
    s = biped.reset(jax.random.PRNGKey(0))
    action, _ = policy(s.obs, jax.random.PRNGKey(1))
    assert action.shape == (biped.action_size,) and np.all(np.abs(np.asarray(action)) <= 1.0)


def test_no_warp_probe_message_on_import():
    """mujoco-mjx prints "Failed to import warp" where Warp is absent; importing the package prints nothing."""
    code = ("from mjx_biped import envs\nimport brax.envs\nimport mjx_biped.env, mjx_biped.ppo.trainer, "
            "mjx_biped.eval.suite, mjx_biped.parity.run")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "Failed to import" not in out.stdout + out.stderr
