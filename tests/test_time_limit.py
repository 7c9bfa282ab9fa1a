"""``train.py --time-limit-s``: a run stops cleanly, with a checkpoint, before its wall-clock budget would be
exceeded and resumes to completion; the policy export of a population run. Toy environment, CPU.

The budget is driven by a fake clock that advances one second per reading, so where a run stops does not
depend on the machine's speed: after update k of a program the budget has read the clock 3k + 1 times
(``program_starts``, then per update ``update_starts``, ``update_ends`` and ``allows_update``), every update
"took" 1 s and a checkpoint save 1 s.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest

from mjx_biped.ppo import checkpoint as ckpt_lib
from mjx_biped.ppo import population, time_budget, trainer
from mjx_biped.ppo.configs import make_config
from mjx_biped.ppo.policy import RECORD_FILES, export_population, load_policy

ROOT = Path(__file__).resolve().parent.parent
# 8 envs x 4 steps = 32 samples per update, one epoch of two minibatches
SIZES = dict(num_envs=8, unroll_length=4, minibatch_size=16, num_epochs=1)
CLI_SIZES = ["--env", "toy", "--num-envs", "8", "--unroll-length", "4", "--minibatch-size", "16", "--epochs", "1"]


class TickClock:
    """A clock that reads 1, 2, 3, ... seconds."""

    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        self.t += 1.0
        return self.t


def fake_budget(limit_s):
    return time_budget.TimeBudget(limit_s, start_s=0.0, clock=TickClock())


def test_time_budget_rejects_bad_limits_and_predicts_from_what_it_timed():
    for bad in (0, -5, math.nan, math.inf, "soon"):
        with pytest.raises(ValueError, match="expected a positive, finite number of seconds"):
            time_budget.TimeBudget(bad)
    b = fake_budget(10.0)
    assert b.allows_start()                     # the first program always starts, however late
    b.program_starts()                          # t = 1
    b.update_starts()                           # 2
    b.update_ends()                             # 3: the first update (compilation included) took 1 s
    assert (b.update_s, b.startup_s) == (1.0, 2.0)
    b.update_starts()                           # 4
    b.clock.t += 5.0                            # a slow second update ...
    b.update_ends()                             # ... ends at 10
    assert b.update_s == 6.0
    b.update_starts()
    b.update_ends()                             # a 1 s update after it: the prediction stays the slowest
    assert b.update_s == 6.0
    b.save_starts()
    b.save_ends()
    assert b.save_s == 1.0
    assert not b.allows_update()                # 15 s of 10 used
    assert not b.allows_start()                 # a second program needs startup 2 s + save 1 s
    b.program_starts()                          # a new program's first update replaces the prediction
    b.update_starts()
    b.update_ends()
    assert b.update_s == 1.0 and b.programs_started == 2


def test_train_stops_before_the_limit_with_a_checkpoint_and_resumes_to_completion(tmp_path):
    cfg = make_config("config1", env="toy", ppo_overrides=dict(SIZES, total_env_steps=12 * 32),
                      network_overrides=dict(policy_hidden=(32, 32), value_hidden=(32, 32)), checkpoint_every_updates=0)
    run = tmp_path / "run"
    tr = trainer.build(cfg)   # compiled once for both calls
    # limit 20 s: after update 6 the clock reads 19 (1 s left = one more update); after update 7, 22
    with pytest.raises(trainer.TimeLimitReached, match=r"stopped after update 7 of 12 .*checkpoint of update 7 "
                                                       r"written") as e:
        trainer.train(cfg, run, time_budget=fake_budget(20.0), progress_line=False, trainer=tr)
    assert e.value.update == 7
    assert ckpt_lib.latest_step(run / "checkpoints") == 7
    assert load_policy(run).step == 7                       # the checkpoint is whole and loadable
    assert len((run / "metrics.csv").read_text().strip().splitlines()) == 1 + 7
    summary = json.loads((run / "summary.json").read_text())["segments"]
    assert summary[-1]["stopped"] == "time limit at update 7"
    _, _, rows = trainer.train(cfg, run, resume=True, progress_line=False, trainer=tr)
    assert [r["update"] for r in rows] == list(range(8, 13))
    assert ckpt_lib.latest_step(run / "checkpoints") == 12
    assert [int(r.split(",")[0]) for r in (run / "metrics.csv").read_text().strip().splitlines()[1:]] == \
        list(range(1, 13))


def test_cli_rejects_a_bad_time_limit(tmp_path, capsys):
    sys.path.insert(0, str(ROOT))
    import train as train_cli
    for bad in ("0", "-3", "nan", "inf"):
        assert train_cli.main([*CLI_SIZES, "--time-limit-s", bad, "--run-dir", str(tmp_path / "x")]) == 2
        assert f"--time-limit-s {float(bad):g}: expected a positive, finite number of seconds" in \
            capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_cli_population_stops_between_programs_resumes_and_exports(tmp_path, capsys, monkeypatch):
    """Two programs (config1's MLP, config2's LSTM): the limit ends the call after the first; the same run
    resumes (the first program already done, the second started afresh); the export writes every member
    with a checkpoint to OUT/<name>/seed<k>."""
    sys.path.insert(0, str(ROOT))
    import train as train_cli
    real = time_budget.TimeBudget
    # train.py builds its budget from this module at run time: give it the fake clock
    monkeypatch.setattr(time_budget, "TimeBudget", lambda limit_s, start_s=None: real(limit_s, 0.0, TickClock()))
    run, out = tmp_path / "pop", tmp_path / "out"
    argv = [*CLI_SIZES, "--total-steps", "96", "--config", "config1", "config2", "--seeds", "0", "--run-dir", str(run)]
    # program 1 (3 updates + its final save) ends with the clock at 12; at 13, 1 s is left, less than the
    # 2 s start + 1 s save that program 2 is predicted to need
    assert train_cli.main([*argv, "--time-limit-s", "14"]) == 0
    log = capsys.readouterr().out
    assert "train.py: time limit: not started" in log and f"--resume {run}" in log
    assert ckpt_lib.latest_step(run / "config1" / "seed0" / "checkpoints") == 3
    assert not (run / "config2" / "seed0" / "checkpoints").exists()
    assert (run / "config2" / "seed0" / "config.json").is_file()      # what the resume reads

    written = export_population(run, out, log=lambda line: None)
    assert written == [out / "config1" / "seed0" / "3"]

    monkeypatch.undo()
    assert train_cli.main(["--resume", str(run)]) == 0
    assert "done:" in capsys.readouterr().out
    for name in ("config1", "config2"):
        assert ckpt_lib.latest_step(run / name / "seed0" / "checkpoints") == 3, name

    from mjx_biped.ppo import policy
    assert policy._main(["export", str(run), str(out)]) == 1          # config1/seed0/3 is there already
    assert "already exported" in capsys.readouterr().err
    out = tmp_path / "out2"
    assert policy._main(["export", str(run), str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    assert json.loads((out / population.POPULATION_FILE).read_text()) == \
        json.loads((run / population.POPULATION_FILE).read_text())
    for name in ("config1", "config2"):
        member = out / name / "seed0"
        assert load_policy(member).config.name == name
        assert not (member / "checkpoints").exists()               # policy-only: no training state
        for f in RECORD_FILES:
            assert (member / f).is_file() == (run / name / "seed0" / f).is_file(), f
        assert (member / "metrics.csv").is_file() and (member / "config.json").is_file()
    assert policy._main(["export", str(run), str(out), "--step", "3"]) == 1
    assert "is a population" in capsys.readouterr().err
