"""Populations trained as one program: a member (configuration, seed) trains as the single run of its
configuration and seed - members of one configuration at several seeds, and members of configurations that differ
only in environment numbers (decay alpha, RSI, the imitation reward); each member's run directory is a single
run's; a whole population resumes; a member whose values become non-finite stops alone.
(Toy environment, small networks; the population trainers are compiled once and shared by the tests.)"""

from __future__ import annotations

import dataclasses
import json
from concurrent.futures import ThreadPoolExecutor

import jax
import numpy as np
import pytest

from mjx_biped.ppo import configs, population, trainer
from mjx_biped.ppo.configs import make_config

SEEDS = (3, 7)
# trainer.build: one compilation per program for the session (conftest.py)
pytestmark = pytest.mark.usefixtures("shared_trainers")


def small_cfg(name="config1"):
    return dataclasses.replace(make_config(
        name, env="toy", network_overrides=dict(policy_hidden=(32, 32), value_hidden=(32, 32)),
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
    single = trainer.build(cfg)                    # one compilation for both seeds' single runs
    # the single runs on a thread while the population trains (two programs compiling at once)
    with ThreadPoolExecutor(max_workers=1) as pool:
        singles = pool.submit(lambda: [trainer.train(dataclasses.replace(cfg, seed=seed), None, num_updates=N,
                                                     progress_line=False, trainer=single) for seed in SEEDS])
        _, ts_pop, hist_pop = trainer.train(cfg, tmp_path / "pop", num_updates=N, progress_line=False, trainer=tr,
                                            seeds=SEEDS)
        singles = singles.result()
    for i, (_, ts_one, hist_one) in enumerate(singles):
        for a, b in zip(leaves(trainer.member(ts_pop, i)), leaves(ts_one)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=2e-4, atol=2e-5)
        for k in ("episode/reward", "total_loss", "approx_kl", "learning_rate"):
            np.testing.assert_allclose([h[k] for h in hist_pop[i]], [h[k] for h in hist_one], rtol=2e-3, atol=1e-4)
    # the two members differ (their seeds do)
    a, b = (np.asarray(jax.tree.leaves(trainer.member(ts_pop, i).params)[0]) for i in range(2))
    assert np.abs(a - b).max() > 1e-3
    # each member's directory is a single run's: config with its seed, metrics, checkpoint
    for seed in SEEDS:
        d = tmp_path / "pop" / "config1" / f"seed{seed}"
        assert configs.TrainConfig.from_dict(json.loads((d / "config.json").read_text())).seed == seed
        rows = (d / "metrics.csv").read_text().strip().splitlines()
        assert [int(r.split(",")[0]) for r in rows[1:]] == list(range(1, N + 1))
        assert not any(c.startswith("finite") for c in rows[0].split(","))   # a single run's metrics.csv columns
        assert (d / "checkpoints" / str(N)).is_dir()
    assert population.read(tmp_path / "pop") == [tmp_path / "pop" / "config1" / f"seed{s}" for s in SEEDS]
    assert population.read(tmp_path / "pop" / "config1" / f"seed{SEEDS[0]}") is None


def test_a_population_resumes_as_if_uninterrupted(pop, tmp_path):
    cfg, tr = pop
    _, ts_full, _ = trainer.train(cfg, tmp_path / "full", num_updates=4, progress_line=False, trainer=tr, seeds=SEEDS)
    trainer.train(cfg, tmp_path / "split", num_updates=2, progress_line=False, trainer=tr, seeds=SEEDS)
    _, ts_res, hist = trainer.train(cfg, tmp_path / "split", resume=True, num_updates=4, progress_line=False,
                                    trainer=tr, seeds=SEEDS)
    assert [h["update"] for h in hist[0]] == [3, 4]
    for a, b in zip(leaves(ts_full), leaves(ts_res)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-6)


# members of four configurations that differ only in environment numbers: one program
MIXED = (("decay05", 3), ("norsi", 7), ("ppo_baseline", 3))


def test_configurations_that_differ_in_numbers_are_one_program_and_train_as_their_single_runs(tmp_path):
    cfgs = [dataclasses.replace(small_cfg(n), seed=s) for n, s in MIXED]
    assert len(population.groups(cfgs)) == 1
    assert population.varying_fields(cfgs) == ("imitation_decay_alpha", "rsi", "imitation_reward")
    N = 2
    # the three single runs (three programs) on two threads while the population trains
    with ThreadPoolExecutor(max_workers=2) as pool:
        singles = [pool.submit(trainer.train, c, None, num_updates=N, progress_line=False) for c in cfgs]
        tr, ts_pop, hist_pop = trainer.train(cfgs, tmp_path, num_updates=N, progress_line=False)
        singles = [f.result() for f in singles]
    assert tr.members == 3 and tr.varying == ("imitation_decay_alpha", "rsi", "imitation_reward")
    for i, (c, (_, ts_one, hist_one)) in enumerate(zip(cfgs, singles)):
        for a, b in zip(leaves(trainer.member(ts_pop, i)), leaves(ts_one)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=2e-4, atol=2e-5)
        for k in ("episode/reward", "total_loss", "reward_per_step"):
            np.testing.assert_allclose([h[k] for h in hist_pop[i]], [h[k] for h in hist_one], rtol=2e-3, atol=1e-4)
        saved = json.loads((tmp_path / c.name / f"seed{c.seed}" / "config.json").read_text())
        assert saved["name"] == c.name and saved["env_overrides"] == c.env_overrides
    # decay05 and ppo_baseline at seed 3 start alike and then differ (only the reward differs)
    assert np.abs(np.asarray(jax.tree.leaves(trainer.member(ts_pop, 0).params)[0])
                  - np.asarray(jax.tree.leaves(trainer.member(ts_pop, 2).params)[0])).max() > 1e-4


def test_other_differences_are_separate_programs():
    base = small_cfg()
    lstm = dataclasses.replace(small_cfg("config2"), seed=1)
    wide = dataclasses.replace(base, ppo=dataclasses.replace(base.ppo, num_envs=32), seed=2)
    assert [[c.seed for c in g] for g in population.groups([base, lstm, dataclasses.replace(base, seed=5), wide])] \
        == [[0, 5], [1], [2]]
    with pytest.raises(configs.ConfigError, match=r"differ in .*'network'.*separate programs"):
        population.check_members([base, lstm])
    with pytest.raises(configs.ConfigError, match="repeat"):
        population.check_members([base, base])
    # the biped: the torso actuation changes the action size, so it is not member data
    world, none = make_config("config1"), make_config("config1", env_overrides={"torso_actuation": "none"})
    assert len(population.groups([world, dataclasses.replace(make_config("decay025"), seed=1), none])) == 2
    assert population.varying_fields([world, make_config("decay025"), make_config("norsi")]) == (
        "reward.imitation_decay_alpha", "reset.rsi")


def test_a_variant_is_its_configuration_with_its_own_overrides_and_shares_its_program():
    cw = make_config("config1+reward.contact_weight=0.6", env_overrides={"reward.torque_scale": 0.3})
    assert cw.name == "config1+reward.contact_weight=0.6"
    assert cw.env_overrides == {"reward.torque_scale": 0.3, "reward.contact_weight": 0.6}
    assert cw.network == make_config("config1").network
    # the variant's own override wins over --env-override; several overrides; a "+" inside a value stays there
    assert make_config("decay05+reward.contact_weight=0.6+reward.speed_weight=1e+0",
                       env_overrides={"reward.contact_weight": 1.0}).env_overrides == {
        "reward.imitation_decay_alpha": 0.5, "reward.contact_weight": 0.6, "reward.speed_weight": 1.0}
    seeds = [dataclasses.replace(c, seed=s) for c in (make_config("config1"), make_config(cw.name)) for s in (0, 1)]
    assert len(population.groups(seeds)) == 1
    assert population.varying_fields(seeds) == ("reward.contact_weight",)
    np.testing.assert_allclose(population.member_values(seeds, ("reward.contact_weight",))["reward.contact_weight"],
                               [1.0, 1.0, 0.6, 0.6])
    assert str(population.member_dir("R", seeds[2])) == "R/config1+reward.contact_weight=0.6/seed0"
    # a variant that changes a shape is a program of its own
    assert len(population.groups([make_config("config1"), make_config("config1+torso_actuation=none")])) == 2
    assert "Configuration 1" in configs.describe(cw.name) and "reward.contact_weight=0.6" in configs.describe(cw.name)
    for bad, match in (("config9+reward.contact_weight=0.6", "unknown configuration 'config9' in"),
                       ("config1+contact_weight", "not PATH=VALUE"),
                       ("config1+reward.x=1+reward.x=2", "twice"),
                       ("config1+terrain.file=a/b", "no '/'")):
        with pytest.raises(configs.ConfigError, match=match):
            make_config(bad)
    with pytest.raises(configs.ConfigError, match="no_such"):
        configs.validate(make_config("config1+reward.no_such=1"))


def test_a_member_with_non_finite_values_stops_alone(pop):
    cfg, tr = pop
    ts = trainer.initial_state(tr, seeds=SEEDS)
    ref, _ = tr.update_fn(trainer.initial_state(tr, seeds=SEEDS), {}, jax.numpy.ones(2, bool))
    ref = jax.device_get(ref)
    poisoned = jax.device_get(ts)
    poisoned = poisoned.replace(params=jax.tree.map(lambda x: x.copy(), poisoned.params))
    leaf = jax.tree.leaves(poisoned.params)[0]
    leaf[1] = np.nan                                        # member 1's first parameter array
    before = jax.device_get(poisoned)
    new, metrics = tr.update_fn(trainer.stack_members([trainer.member(poisoned, i) for i in range(2)], tr.mesh,
                                                      tr.state_spec), {}, jax.numpy.ones(2, bool))
    assert list(np.asarray(metrics["finite_params"])) == [1.0, 0.0]
    assert trainer.non_finite(metrics) == ["", "loss and parameters"]
    new = jax.device_get(new)
    for a, b in zip(leaves(trainer.member(new, 0)), leaves(trainer.member(ref, 0))):   # member 0 goes on
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    for a, b in zip(leaves(trainer.member(new, 1)), leaves(trainer.member(before, 1))):  # member 1 is kept
        np.testing.assert_array_equal(a, b)
    assert list(np.asarray(new.update)) == [1, 0]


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
    assert "2 members ['config1/seed4', 'config1/seed5']" in out and "config1/seed5 | update 2/2" in out
    assert train_cli.main([*common, "--seeds", "4", "5", "--seed", "1", "--run-dir", str(tmp_path / "x")]) == 2
    assert "not both" in capsys.readouterr().err
    # a run directory the checkpoint store cannot read back is refused before training
    assert train_cli.main([*common, "--run-dir", str(tmp_path / "w=[1]")]) == 2
    assert "contains '['" in capsys.readouterr().err and not (tmp_path / "w=[1]").exists()
    assert train_cli.main(["--resume", str(d)]) == 0
    assert "resumed from" in capsys.readouterr().out
    for seed in (4, 5):
        rows = (d / "config1" / f"seed{seed}" / "metrics.csv").read_text().strip().splitlines()
        assert [int(r.split(",")[0]) for r in rows[1:]] == [1, 2, 3]
        assert (d / "config1" / f"seed{seed}" / "training_curve.png").is_file()
    # two configurations x one seed: one program of two members; config2 (an LSTM) a second program
    assert train_cli.main([*common, "--config", "config1", "norsi", "config2", "--seeds", "1", "--run-dir",
                           str(tmp_path / "mix"), "--max-updates", "1"]) == 0
    out = capsys.readouterr().out
    assert "program 1 of 2: 2 members ['config1/seed1', 'norsi/seed1']" in out and "program 2 of 2: 1 members" in out
    assert [p.relative_to(tmp_path / "mix").as_posix() for p in population.read(tmp_path / "mix")] == [
        "config1/seed1", "norsi/seed1", "config2/seed1"]
    for name in ("config1", "norsi", "config2"):
        assert (tmp_path / "mix" / name / "seed1" / "checkpoints" / "1").is_dir()
    # a variant of a configuration: its member directory is named by the whole string, its override recorded
    variant = "config1+imitation_decay_alpha=0.5"
    assert train_cli.main([*common, "--config", "config1", variant, "--seeds", "1", "--run-dir",
                           str(tmp_path / "var"), "--max-updates", "1"]) == 0
    assert f"2 members ['config1/seed1', '{variant}/seed1']" in capsys.readouterr().out
    assert json.loads((tmp_path / "var" / variant / "seed1" / "config.json").read_text())["env_overrides"] == {
        "imitation_decay_alpha": 0.5}
    # a population of one seed is that seed's single run
    assert train_cli.main([*common, "--seeds", "9", "--run-dir", str(tmp_path / "one"), "--max-updates", "1"]) == 0
    assert json.loads((tmp_path / "one" / "config.json").read_text())["seed"] == 9
