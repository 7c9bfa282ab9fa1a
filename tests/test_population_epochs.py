"""scripts/population_epochs.py: epochs computed per update from hand-made metrics (no JAX)."""

import csv
import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "scripts"))
import population_epochs as pe  # noqa: E402


def test_epochs_from_sgd_steps():
    # 64 minibatches x 5 epochs: stopped at step 0 of epoch 0 -> 1 epoch; 63 kept -> stop in epoch 0 -> 1;
    # 64 kept -> stop at the first step of epoch 1 -> 2; 200 kept -> epoch 3 -> 4; not stopped -> 5
    got = pe.epochs_computed([0, 63, 64, 200, 320], [1, 1, 1, 1, 0], n_minibatches=64, num_epochs=5)
    np.testing.assert_array_equal(got, [1, 1, 2, 4, 5])


def _member(root: Path, name: str, seed: int, sgd_steps, stopped):
    d = root / name / f"seed{seed}"
    d.mkdir(parents=True)
    (d / "config.json").write_text(json.dumps({"ppo": {"num_envs": 4, "unroll_length": 2, "minibatch_size": 2,
                                                       "num_epochs": 3}}))   # 4 minibatches per epoch
    with open(d / "metrics.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["update", "sgd_steps", "kl_stopped"])
        w.writerows([i, s, k] for i, (s, k) in enumerate(zip(sgd_steps, stopped)))


def test_population_max_over_members(tmp_path):
    _member(tmp_path, "a", 0, [0, 12, 5], [1, 0, 1])    # epochs 1, 3, 2
    _member(tmp_path, "b", 1, [9, 3, 4, 7], [1, 1, 1, 1])  # epochs 3, 1, 2 (+ an update the other lacks)
    r = pe.population_epochs(tmp_path)
    assert r["updates"] == 3
    assert r["own"] == {"a/seed0": pytest.approx(2.0), "b/seed1": pytest.approx(2.0)}
    assert r["max"] == pytest.approx((3 + 3 + 2) / 3)


def test_bad_input_names_the_problem(tmp_path):
    with pytest.raises(ValueError, match="population run directory"):
        pe.population_epochs(tmp_path)
    _member(tmp_path, "a", 0, [1], [1])
    d = tmp_path / "a" / "seed1"
    d.mkdir()
    (d / "config.json").write_text((tmp_path / "a" / "seed0" / "config.json").read_text())
    (d / "metrics.csv").write_text("update,reward\n0,1.0\n")
    with pytest.raises(ValueError, match="sgd_steps and kl_stopped"):
        pe.population_epochs(tmp_path)
