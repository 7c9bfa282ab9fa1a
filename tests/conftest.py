"""Test-session settings that must precede the first ``import mujoco``, and fixtures shared by test modules."""

import os

# Offscreen rendering on a CPU-only machine (Debian package libosmesa6); MuJoCo reads this on import.
os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

# XLA's CPU backend without LLVM's optimisations (read when JAX starts its backend, before any test runs): most of
# the suite's time is compiling small programs run for a few steps, and at level 0 they compile in about 60 % of
# the time and run about 2.4 times slower. Floating-point semantics are the same (no fast-math either way), so
# results differ only by float round-off (e.g. fused multiply-adds). Subprocesses that set XLA_FLAGS add to this.
XLA_TEST_FLAGS = "--xla_backend_optimization_level=0"
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + XLA_TEST_FLAGS).strip()

import dataclasses  # noqa: E402
import json  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def _built_trainers():
    return {}


@pytest.fixture
def shared_trainers(_built_trainers, monkeypatch):
    """``mjx_biped.ppo.trainer.build`` for the test session: a build of the same program as an earlier one (the
    same environment, environment overrides, network, PPO settings, population size and varying fields: all
    that ``build`` reads of its config) returns the earlier build's compiled functions, with the caller's
    config, instead of compiling them again; builds given devices or an environment are built as usual.
    Tests that build or train the same small program (a resume, a population's single runs, the CLI) then
    compile it once per session rather than once per test. Compiled functions keep no state between calls."""
    from mjx_biped.ppo import trainer

    real = trainer.build

    def build(cfg, devices=None, env=None, members: int = 1, varying=()):
        if devices is not None or env is not None:
            return real(cfg, devices=devices, env=env, members=members, varying=varying)
        program = {k: cfg.to_dict()[k] for k in ("env", "env_overrides", "network", "ppo")}
        key = (json.dumps(program, sort_keys=True, default=str), members, tuple(varying))
        if key not in _built_trainers:
            _built_trainers[key] = real(cfg, members=members, varying=varying)
        else:   # what build checks first, for every caller's config
            import jax
            from mjx_biped.ppo.configs import validate
            validate(cfg, len(jax.devices()))
        return dataclasses.replace(_built_trainers[key], cfg=cfg)

    monkeypatch.setattr(trainer, "build", build)
    return build
