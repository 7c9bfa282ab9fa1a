"""A population of seeds trained as one program: member k trains as the single run of seed k, each member's
run directory is a single run's, and a whole population resumes from its members' checkpoints.
(Toy environment, small networks; one population trainer is compiled and shared by the tests.)"""

from __future__ import annotations

import dataclasses
import json

import jax
import numpy as np
import pytest

from mjx_biped.ppo import configs, trainer
from mjx_biped.ppo.configs import make_config

SEEDS = (3, 7)


def small_cfg():
    return dataclasses.replace(make_config(
        "config1", env="toy", network_overrides=dict(policy_hidden=(32, 32), value_hidden=(32, 32)),
        ppo_overrides=dict(total_env_steps=16 * 8 * 6, num_envs=16, unroll_length=8, minibatch_size=32,
                           num_epochs=2)), checkpoint_every_updates=0)


@pytest.fixture(scope="module")
def pop():
    cfg = small_cfg()
    return cfg, trainer.build(cfg, members=len(SEEDS))


def leaves(ts):
    return jax.tree.leaves((ts.params, ts.opt_state, ts.normalizer, ts.key))


def test_a_member_trains_as_the_single_run_of_its_seed(pop, tmp_path):
    cfg, tr = pop
    N = 3
    _, ts_pop, hist_pop = trainer.train(cfg, tmp_path / "pop", num_updates=N, progress_line=False, trainer=tr,
                                        seeds=SEEDS)
    single = trainer.build(cfg)                    # one compilation for both seeds' single runs
    for i, seed in enumerate(SEEDS):
        _, ts_one, hist_one = trainer.train(dataclasses.replace(cfg, seed=seed), None, num_updates=N,
                                            progress_line=False, trainer=single)
        for a, b in zip(leaves(trainer.member(ts_pop, i)), leaves(ts_one)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=2e-4, atol=2e-5)
        for k in ("episode/reward", "total_loss", "approx_kl", "learning_rate"):
            np.testing.assert_allclose([h[k] for h in hist_pop[i]], [h[k] for h in hist_one], rtol=2e-3, atol=1e-4)
    # the two members differ (their seeds do)
    a, b = (np.asarray(jax.tree.leaves(trainer.member(ts_pop, i).params)[0]) for i in range(2))
    assert np.abs(a - b).max() > 1e-3
    # each member's directory is a single run's: config with its seed, metrics, checkpoint
    for seed in SEEDS:
        d = tmp_path / "pop" / f"seed{seed}"
        assert configs.TrainConfig.from_dict(json.loads((d / "config.json").read_text())).seed == seed
        rows = (d / "metrics.csv").read_text().strip().splitlines()
        assert [int(r.split(",")[0]) for r in rows[1:]] == list(range(1, N + 1))
        assert (d / "checkpoints" / str(N)).is_dir()
    assert trainer.read_population(tmp_path / "pop") == list(SEEDS)
    assert trainer.read_population(tmp_path / "pop" / f"seed{SEEDS[0]}") is None


def test_a_population_resumes_as_if_uninterrupted(pop, tmp_path):
    cfg, tr = pop
    _, ts_full, _ = trainer.train(cfg, tmp_path / "full", num_updates=4, progress_line=False, trainer=tr, seeds=SEEDS)
    trainer.train(cfg, tmp_path / "split", num_updates=2, progress_line=False, trainer=tr, seeds=SEEDS)
    _, ts_res, hist = trainer.train(cfg, tmp_path / "split", resume=True, num_updates=4, progress_line=False,
                                    trainer=tr, seeds=SEEDS)
    assert [h["update"] for h in hist[0]] == [3, 4]
    for a, b in zip(leaves(ts_full), leaves(ts_res)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)


def test_bad_populations_are_named(pop):
    cfg, tr = pop
    with pytest.raises(configs.ConfigError, match="repeat"):
        trainer.train(cfg, None, num_updates=1, trainer=tr, seeds=(1, 1))
    with pytest.raises(ValueError, match="population size"):
        trainer.train(cfg, None, num_updates=1, trainer=tr, seeds=(1, 2, 3))
    with pytest.raises(configs.ConfigError, match="members=0"):
        trainer.build(cfg, members=0)


def test_cli_trains_and_resumes_a_population(tmp_path, capsys):
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    import train as train_cli
    d = tmp_path / "pop"
    common = ["--env", "toy", "--num-envs", "8", "--unroll-length", "4", "--minibatch-size", "16", "--epochs", "1",
              "--total-steps", "96"]
    assert train_cli.main([*common, "--seeds", "4", "5", "--run-dir", str(d), "--max-updates", "2"]) == 0
    out = capsys.readouterr().out
    assert "population of seeds [4, 5]" in out and "seed 5 | update 2/2" in out
    assert train_cli.main([*common, "--seeds", "4", "5", "--seed", "1", "--run-dir", str(tmp_path / "x")]) == 2
    assert "not both" in capsys.readouterr().err
    assert train_cli.main(["--resume", str(d)]) == 0
    assert "resumed from" in capsys.readouterr().out
    for seed in (4, 5):
        rows = (d / f"seed{seed}" / "metrics.csv").read_text().strip().splitlines()
        assert [int(r.split(",")[0]) for r in rows[1:]] == [1, 2, 3]
        assert (d / f"seed{seed}" / "training_curve.png").is_file()
    # a population of one seed is that seed's single run
    assert train_cli.main([*common, "--seeds", "9", "--run-dir", str(tmp_path / "one"), "--max-updates", "1"]) == 0
    assert json.loads((tmp_path / "one" / "config.json").read_text())["seed"] == 9
