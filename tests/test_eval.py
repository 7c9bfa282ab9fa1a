"""Evaluation suite: metric definitions on hand-made trajectories, grid shapes, Table 1, a tiny grid end to end
on CPU (an untrained policy restored through the checkpoint path), and the video writer.

The end-to-end part shares one module-scoped evaluation: two environments (plane, noisy), one compiled
rollout each, tiny grids, short horizons.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from concurrent.futures import ThreadPoolExecutor


import numpy as np
import pytest

from mjx_biped.eval import demos as D
from mjx_biped.eval import metrics as M
from mjx_biped.eval import report as R

DT = 0.01


# ----------------------------------------------------------------------------------- hand-made traces
def walk(speed, T, x0=0.0):
    return x0 + speed * DT * np.arange(T + 1)


def term_at(T, fall=None):
    t = np.zeros(T + 1)
    if fall is not None:
        t[fall:] = 1.0
    return t


def test_fall_step_and_survival():
    T = 100
    term = np.stack([term_at(T), term_at(T, 40), term_at(T, 1), term_at(T, 100)])
    np.testing.assert_array_equal(M.fall_step(term), [101, 40, 1, 100])
    np.testing.assert_array_equal(M.survived(term, 100), [True, False, False, False])
    np.testing.assert_array_equal(M.survived(term, 99), [True, False, False, True])
    # a flag at index 0 (the reset state) is not a fall
    t0 = term_at(T)
    t0[0] = 1.0
    assert M.fall_step(t0[None])[0] == T + 1


def test_mean_speed_excludes_warmup():
    T = 500
    # 0.2 m/s during a 1 s warm-up, then 1.5 m/s: the warm-up must not enter the mean
    v = np.where(np.arange(T) < 100, 0.2, 1.5)
    x = np.concatenate([[0.0], np.cumsum(v * DT)])[None]
    assert M.mean_speed(x, DT, 100, T)[0] == pytest.approx(1.5)
    assert M.mean_speed(x, DT, 0, T)[0] == pytest.approx((0.2 * 1 + 1.5 * 4) / 5)


def test_velocity_cells_drop_fallen_trials_and_mse():
    T = 300
    cmd = np.array([0.5, 1.0, 2.0])
    # cell 0: two trials at 0.5 and 0.7; cell 1: one trial at 0.9 and one that falls (moving at 3 m/s);
    # cell 2: both fall -> no realised speed
    x = np.stack([walk(0.5, T), walk(0.7, T), walk(0.9, T), walk(3.0, T), walk(2.0, T), walk(2.0, T)])
    term = np.stack([term_at(T), term_at(T), term_at(T), term_at(T, 150), term_at(T, 10), term_at(T, 20)])
    v = M.mean_speed(x, DT, 100, T)
    ok = M.survived(term, T)
    mean, sd, n = M.group_mean(v, ok, np.repeat(np.arange(3), 2), 3)
    np.testing.assert_allclose(mean[:2], [0.6, 0.9])
    assert math.isnan(mean[2]) and list(n) == [2, 1, 0]
    assert sd[0] == pytest.approx(0.1)
    mse, n_fell = M.velocity_mse(mean, cmd)
    assert mse == pytest.approx((0.1 ** 2 + 0.1 ** 2) / 2)
    assert n_fell == 1
    np.testing.assert_array_equal(M.within_band(mean, cmd), [False, True, False])


def test_range_is_capped_and_stops_at_the_fall():
    T = 2000
    x = np.stack([
        walk(1.0, T),                  # 20 m in 20 s -> capped at 10
        walk(1.0, T),                  # falls at 3 s (3 m); keeps sliding afterwards (ignored)
        walk(-0.2, T),                 # walks backwards -> range 0
        np.concatenate([walk(1.0, 500), 5.0 - 0.5 * DT * np.arange(1, T - 499)]),  # 5 m then back to 2.5
    ])
    term = np.stack([term_at(T), term_at(T, 300), term_at(T), term_at(T)])
    np.testing.assert_allclose(M.max_range(x, term, T), [10.0, 3.0, 0.0, 5.0])
    # the time limit also bounds the range
    np.testing.assert_allclose(M.max_range(x, term, 400), [4.0, 3.0, 0.0, 4.0])


def test_goal_success():
    T = 2000
    x = np.stack([walk(1.0, T), walk(1.0, T), walk(0.4, T), walk(0.8, T)])
    # 1: reaches 10 m at 10 s; 2: falls at 9 s; 3: 8 m in 20 s (times out); 4: reaches 10 m at 12.5 s
    term = np.stack([term_at(T), term_at(T, 900), term_at(T), term_at(T, 1300)])
    np.testing.assert_array_equal(M.goal_success(x, term, T), [True, False, False, True])
    np.testing.assert_array_equal(M.goal_success(x, term, 1200), [True, False, False, False])
    # of the failures only 2 fell (4 falls after its goal; with the limit at 12 s it times out standing)
    np.testing.assert_array_equal(M.fell_before_goal(x, term, T), [False, True, False, False])
    np.testing.assert_array_equal(M.fell_before_goal(x, term, 1200), [False, True, False, False])
    np.testing.assert_array_equal(M.fell_before_goal(x, term, 800), [False, False, False, False])
    np.testing.assert_array_equal(M.done_for_goal(x, term), [True, True, False, True])
    # the early-stop test on a segment (start position prepended) sees the goal and the fall
    assert M.done_for_goal(np.array([[3.0, 8.0, 13.5]]), np.zeros((1, 3)))[0]
    assert not M.done_for_goal(np.array([[3.0, 8.0, 12.5]]), np.zeros((1, 3)))[0]


def test_rotation_success_needs_survival_and_forward_progress():
    T = 500
    x = np.stack([walk(1.0, T), walk(-0.1, T), walk(1.0, T)])
    term = np.stack([term_at(T), term_at(T), term_at(T, 250)])
    np.testing.assert_array_equal(M.rotation_success(x, term, T), [True, False, False])
    # the authors' cell rule: at least 2 of 3 trials
    s = np.array([True, True, False, True, False, False])
    np.testing.assert_array_equal(M.cell_rule_success(s, np.repeat([0, 1], 3), 2), [True, False])


def test_smoothed_speed_and_tracking_on_a_known_profile():
    T = 1000
    t = DT * np.arange(T + 1)
    a = 0.2
    x = (0.5 * a * t ** 2)[None]                       # speed a t exactly; a centred difference is exact
    v = M.smoothed_speed(x, DT, 100)
    np.testing.assert_allclose(v[0, 50:-50], a * t[50:-50], atol=1e-9)
    assert np.isnan(v[0, :50]).all() and np.isnan(v[0, -50:]).all()
    e = M.tracking_errors(x, term_at(T)[None], (a * t)[None], DT, 100, 200)
    assert e["rmse_mps"][0] == pytest.approx(0.0, abs=1e-9) and not e["fell"][0]
    # a lag of 0.5 s behind the same command: mean error -a * 0.5
    e = M.tracking_errors(x, term_at(T)[None], (a * (t + 0.5))[None], DT, 100, 200)
    assert e["mean_error_mps"][0] == pytest.approx(-0.1)
    # after a fall nothing is compared
    e = M.tracking_errors(x, term_at(T, 100)[None], (a * t)[None], DT, 100, 200)
    assert e["n_steps_compared"][0] == 0 and e["fell"][0]


def test_metric_input_errors():
    with pytest.raises(ValueError, match="shape"):
        M.fall_step(np.zeros(10))
    with pytest.raises(ValueError, match="n_steps"):
        M.survived(np.zeros((2, 11)), 11)
    with pytest.raises(ValueError, match="warmup"):
        M.mean_speed(np.zeros((2, 11)), DT, 10, 10)
    with pytest.raises(ValueError, match="differ"):
        M.velocity_mse(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="shape"):
        M.rotation_success(np.zeros((2, 11)), np.zeros((2, 12)), 5)



def test_walk_acceptance_test_on_hand_made_trials():
    d = D.make_demos(("walk",))[0]
    assert d.shape == (13, 8) and d.duration_s == 40.0 and d.stop_on_goal
    np.testing.assert_allclose(d.axis("speed_mps")[[0, -1]], [0.4, 1.6])
    T = d.n_steps(DT)
    cmd = d.cell_values()["speed_mps"]
    # every trial walks at 1.1 x its command after a 1 s warm-up at half the command, except trial 0 of
    # every cell, which falls at 5 s: success 7/8 = 0.875 (< 0.90 -> fail) and |v - v*| = 0.1 v* on the others
    v = np.where(np.arange(T)[None] < 100, 0.5 * cmd[:, None], 1.1 * cmd[:, None])
    x = np.concatenate([np.zeros((d.size, 1)), np.cumsum(v * DT, axis=1)], axis=1)
    term = np.zeros_like(x)
    term[0::8, 500:] = 1.0
    r = D._walk(d, {"x_m": x, "terminated": term}, DT)["scalars"]
    assert r["walk_success"] == pytest.approx(7 / 8)
    assert r["walk_mean_abs_speed_error_mps"] == pytest.approx(0.1 * cmd[cmd > 0].reshape(13, 8)[:, 1:].mean(),
                                                               rel=1e-3)
    assert r["walk_pass"] is False
    term[:] = 0.0                                   # nobody falls: 100 %, mean error 0.1 x 1.0 m/s = 0.1 -> pass
    r = D._walk(d, {"x_m": x, "terminated": term}, DT)["scalars"]
    assert r["walk_success"] == 1.0 and r["walk_mean_abs_speed_error_mps"] == pytest.approx(0.1, rel=1e-3)
    assert r["walk_pass"] is True
    # 0.4 m/s x 1.1 = 0.44 m/s needs 23.7 s for 10 m (inside 40 s); at half speed nobody at 0.4 m/s arrives
    slow = np.concatenate([np.zeros((d.size, 1)), np.cumsum(0.5 * v * DT, axis=1)], axis=1)
    r = D._walk(d, {"x_m": slow, "terminated": term}, DT)
    assert r["arrays"]["success_vs_speed"][0] == 0.0 and r["arrays"]["success_vs_speed"][-1] == 1.0

# ----------------------------------------------------------------------------------- grids
def test_full_grids_have_the_paper_sizes():
    g = {d.name: d for d in D.make_demos()}
    assert g["velocity"].shape == (41, 5)
    assert g["rotation"].shape == (31, 10, 3)
    assert g["noisy"].shape == (2, 4, 20, 10, 3)
    np.testing.assert_allclose(g["rotation"].axis("ramp_deg")[[0, 15, -1]], [-15, 0, 15])
    np.testing.assert_allclose(g["noisy"].axis("amplitude_m")[[0, -1]], [0.01, 0.20])
    assert g["noisy"].duration_s == 20.0 and g["noisy"].stop_on_goal
    prof = np.asarray(g["tracking"].profile_mps)
    assert prof.size == 21 and prof.max() == pytest.approx(2.0) and prof[0] == prof[-1]
    assert D.make_demos(("velocity",), trials=2)[0].shape == (41, 2)


def test_noisy_success_at_the_commands_that_reach_the_goal_in_time():
    """Hand-made traces: every trial walks exactly its command and never falls, so it reaches 10 m within 20 s
    where the command is at least 0.5 m/s (0.6 ... 2.0 m/s: 8 of the 10 speeds) and nowhere else; one trial
    in each 1.0 m/s cell of NP1 falls at once. The paper's success counts the slow columns; the extra score
    is over the reachable commands only. The slow columns' failures ran out of time; only the falls count as
    fell."""
    (d,) = D.make_demos(("noisy",), trials=1)
    n = d.n_steps(DT)
    speed = d.cell_values()["speed_mps"]
    x = speed[:, None] * DT * np.arange(n + 1)[None, :]
    term = np.zeros_like(x, dtype=bool)
    plane = np.repeat(np.arange(2), d.size // 2)
    falls = (plane == 1) & np.isclose(speed, 1.0)
    term[falls, 1:] = True
    cause = np.where(term, 2, 0).astype(np.int32)                        # the falls: torso too low
    out = d.summarise({"x_m": x, "terminated": term, "termination_cause": cause}, DT)
    sc, ar = out["scalars"], out["arrays"]
    assert sc["success_NP0"] == pytest.approx(8 / 10) and sc["success_NP0_cmd_reaches_goal"] == pytest.approx(1.0)
    assert sc["success_NP1"] == pytest.approx(7 / 10) and sc["success_NP1_cmd_reaches_goal"] == pytest.approx(7 / 8)
    np.testing.assert_allclose(ar["success_vs_speed_NP0"], [0, 0, 1, 1, 1, 1, 1, 1, 1, 1])
    np.testing.assert_allclose(ar["success_vs_speed_NP1"], [0, 0, 1, 1, 0, 1, 1, 1, 1, 1])
    np.testing.assert_array_equal(ar["trial_fell"], falls.reshape(d.shape))
    np.testing.assert_allclose(ar["fell_vs_speed_NP0"], np.zeros(10))
    np.testing.assert_allclose(ar["fell_vs_speed_NP1"], [0, 0, 0, 0, 1, 0, 0, 0, 0, 0])
    assert not np.any(ar["trial_fell"] & ar["trial_success"])
    assert sc["fell_NP0"] == 0.0 and sc["fell_NP1"] == pytest.approx(falls.sum() / (d.size // 2))
    np.testing.assert_array_equal(ar["trial_fall_cause"], np.where(falls, 2, 0).reshape(d.shape))
    assert list(ar["fall_cause_names"]) == ["none", "pitch", "low", "high", "non-finite"]
    np.testing.assert_array_equal(ar["fall_cause_counts_NP0"], [0, 0, 0, 0, 0])
    np.testing.assert_array_equal(ar["fall_cause_counts_NP1"], [0, 0, falls.sum(), 0, 0])


def test_fall_cause_is_read_at_the_fall_step():
    """Three hand-made trials of 5 steps: falls at step 2 (pitch, cause code 1 from then on), at step 4 (the
    code changes after the fall: only the fall step's counts), and none (0 even where the code is not 0)."""
    term = np.array([[0, 0, 1, 1, 1, 1], [0, 0, 0, 0, 1, 1], [0, 0, 0, 0, 0, 0]], float)
    cause = np.array([[0, 0, 1, 1, 1, 1], [0, 0, 0, 0, 3, 2], [0, 2, 2, 0, 0, 0]], np.int32)
    np.testing.assert_array_equal(M.fall_cause(term, cause), [1, 3, 0])
    with pytest.raises(ValueError, match="termination_cause has shape"):
        M.fall_cause(term, cause[:, :4])


def test_every_cell_gets_its_own_reset_parameters():
    (d,) = D.make_demos(("noisy",))
    p = d.reset_params(n_knots=1)
    N = d.size
    assert p["speed_profile_mps"].shape == (N, 1) and p["terrain_id"].shape == (N,)
    combos = set(zip(p["terrain_id"].tolist(), np.round(p["terrain_amplitude_m"], 4).tolist(),
                     np.round(p["speed_profile_mps"][:, 0], 4).tolist()))
    assert len(combos) == N // d.shape[-1]                    # every (plane, gamma, amplitude, speed) once
    assert set(p["terrain_id"].tolist()) == set(range(8))
    (r,) = D.make_demos(("rotation",))
    p = r.reset_params(n_knots=21)
    assert p["speed_profile_mps"].shape == (r.size, 21)
    assert np.all(p["speed_profile_mps"] == p["speed_profile_mps"][:, :1])   # constant commands
    np.testing.assert_allclose(np.rad2deg(p["ramp_rad"]).reshape(r.shape)[:, 0, 0], r.axis("ramp_deg"), atol=1e-4)
    (t,) = D.make_demos(("tracking",))
    with pytest.raises(ValueError, match="knots"):
        t.reset_params(n_knots=1)


def test_batch_sizes_share_compilations_without_padding_tiny_demos_to_thousands():
    from mjx_biped.eval.suite import batch_sizes
    full = batch_sizes(D.make_demos())
    assert full["noisy"] == 4800 and full["rotation"] == 930
    assert full["videos_noisy"] == 1 and full["tracking"] == full["joints"] == full["videos_plane"] == 15
    assert full["velocity"] == 205 and full["walk"] == 104      # own sizes: not padded to the largest small one
    quick = batch_sizes(D.make_demos(quick=True))             # CPU-sized: one batch per environment
    assert len({quick[n] for n in ("velocity", "rotation", "tracking", "joints", "videos_plane")}) == 1
    assert set(batch_sizes(D.make_demos(quick=True), max_batch=2).values()) == {2}


def test_bad_demo_requests():
    with pytest.raises(ValueError, match="unknown demo"):
        D.make_demos(("velocity", "sprint"))
    with pytest.raises(ValueError, match="trials"):
        D.make_demos(("velocity",), trials=0)
    with pytest.raises(ValueError, match="ramp"):
        D.Demo("x", "plane", (("ramp_deg", [20.0]), ("trial", [0])), duration_s=1.0, description="")
    with pytest.raises(ValueError, match="trial"):
        D.Demo("x", "plane", (("speed_mps", [1.0]),), duration_s=1.0, description="")


# ----------------------------------------------------------------------------------- table 1
def _fake_results(group, vel_mse, succ, cfg_name="config1"):
    return {"velocity": {"scalars": {"velocity_mse": vel_mse}},
            "rotation": {"scalars": {"success_rotation": succ}},
            "_meta": {"group": group, "train_config": {"name": cfg_name}}}


def test_table1_rows_paper_rows_and_comparison(tmp_path):
    res = {"a": _fake_results("config1 [torso=world]", 0.01, 0.95),
           "b": _fake_results("config1 [torso=world]", 0.03, 0.85)}
    md, csv_path = R.write_table1(res, tmp_path)
    text = md.read_text()
    assert "| a |" in text and "mean +- SD over 2 seeds" in text
    for name in R.PAPER_TABLE1:
        assert f"*paper: {name}*" in text
    rows = R.table_rows(res)
    ours = [r for r in rows if r["kind"] == "ours"]
    assert math.isnan(ours[0]["success_np0"])                # noisy demo not run -> blank
    mean = [r for r in rows if r["kind"].startswith("ours (mean")][0]
    assert mean["velocity_mse"] == pytest.approx(0.02) and mean["success_rotation_sd"] == pytest.approx(
        np.std([0.95, 0.85], ddof=1))
    cmp = R.compare_to_paper(ours[0])                        # paper config 1: 0.0309, 0.923
    assert cmp["velocity_mse"] == "better" and cmp["success_rotation"] == "better" and cmp["range_np0"] == ""
    assert R.compare_to_paper(ours[1])["success_rotation"] == "worse"
    paper = [r for r in rows if r["kind"] == "paper (published)"]
    assert paper[0]["row"] == "paper: Configuration 1" and paper[0]["velocity_mse"] == 0.0309
    assert csv_path.read_text().count("paper (published)") == len(R.PAPER_TABLE1)


def test_table1_pools_only_seeds_and_never_compares_a_quick_grid():
    def res(seed, envs, quick=False):
        r = _fake_results("config1 [torso=world]", 0.01 * (seed + 1), 0.95)
        r["_meta"]["train_config"] = {"name": "config1", "seed": seed, "ppo": {"num_envs": envs},
                                      "log_every_updates": seed + 1}
        r["_meta"]["eval_config"] = {"quick": quick}
        return r
    seeds = R.table_rows({"s0": res(0, 8192), "s1": res(1, 8192)})
    assert sum(r["kind"] == "ours (mean over seeds)" for r in seeds) == 1      # seed and bookkeeping differ
    recipes = R.table_rows({"cpu": res(0, 256), "gpu": res(0, 8192)})
    assert not any(r["kind"] == "ours (mean over seeds)" for r in recipes)      # two recipes, not two seeds
    quick = R.table_rows({"q": res(0, 8192, quick=True)})
    q = [r for r in quick if r["kind"] == "ours"][0]
    assert q["row"] == "q (quick grid)" and q["paper_row"] == ""
    assert set(R.compare_to_paper(q).values()) == {""}
    # the figures group the same way: two recipes of one configuration are two curves, each named by its policy
    assert list(R._groups({"cpu": res(0, 256), "gpu": res(0, 8192)}, "velocity")) == ["cpu", "gpu"]
    assert {k: len(v) for k, v in R._groups({"s0": res(0, 8192), "s1": res(1, 8192)}, "velocity").items()} == {
        "config1 [torso=world]": 2}


def test_table1_pools_a_preset_recipe_with_the_variant_that_spells_it():
    """config1 trained by a preset with environment overrides and the variant config1+... naming the same overrides
    trained the same thing: seeds of one recipe (compared with the paper's row); another weight is another recipe."""
    def res(name, seed, weight):
        r = _fake_results(f"{name} [torso=world]", 0.01 * (seed + 1), 0.9)
        r["_meta"]["train_config"] = {"name": name, "seed": seed, "network": {"kind": "mlp"},
                                      "ppo": {"num_envs": 8192}, "env": {"reward": {"torso_pitch_weight": weight}}}
        return r
    variant = "config1+reward.torso_pitch_weight=0.5"
    rows = R.table_rows({"s0": res("config1", 0, 0.5), "s1": res(variant, 1, 0.5), "s2": res(variant, 2, 0.5),
                         "other": res(variant, 0, 0.25)})
    means = [r for r in rows if r["kind"] == "ours (mean over seeds)"]
    assert len(means) == 1 and means[0]["n"] == 3 and means[0]["paper_row"] == "Configuration 1"
    assert means[0]["velocity_mse"] == pytest.approx(0.02)


# ----------------------------------------------------------------------------------- CLI errors
def test_eval_help_lists_the_everyday_flags_first_and_every_demo(capsys):
    import eval as eval_cli
    with pytest.raises(SystemExit):
        eval_cli.parse_args(["--help"])
    out = capsys.readouterr().out
    summary = "Evaluate trained policies on the paper's demos"
    assert out.count(summary) == 1
    advanced = out.index("advanced: pools and MJX solver")
    for flag in ("--checkpoint", "--simbicon", "--demos", "--quick", "--max-batch", "--batch-policies"):
        assert out.index(f"  {flag}") < advanced, flag
    for flag in ("--merge-table", "--shrink", "--solver-loop", "--cholesky", "--linesearch", "--compile-cache"):
        assert out.index(f"  {flag}") > advanced, flag
    listed = out.split("Demos:")[1].split("(")[0]
    assert [d.strip() for d in listed.split(",")] == list(D.DEMOS)


def test_eval_cli_without_checkpoint_says_so(tmp_path, monkeypatch, capsys):
    import eval as eval_cli
    from mjx_biped.eval import policy as P
    monkeypatch.setattr(P, "CHECKPOINTS_DIR", tmp_path / "none")
    assert eval_cli.main(["--out", str(tmp_path / "out")]) == 1
    assert "no shipped checkpoint" in capsys.readouterr().err
    assert eval_cli.main(["--demos", "velocity,sprint"]) == 2
    assert eval_cli.main(["--checkpoint", str(tmp_path / "missing"), "--out", str(tmp_path / "o")]) == 1
    assert "does not exist" in capsys.readouterr().err


def test_eval_env_overrides_reach_the_rule_and_refuse_what_the_evaluation_sets(capsys):
    """An evaluation override (``eval.py --env-override``) lands over the policy's training overrides and reaches
    the termination rule; the labels' tag names it; paths the evaluation sets itself, and unknown paths, are
    errors naming the path."""
    from mjx_biped.env import rewards
    from mjx_biped.eval import suite
    import eval as eval_cli

    class _Policy:
        label, env_overrides = "p", {"reward.speed_weight": 0.6}
    noisy = [d for d in D.make_demos(("noisy",)) if d.name == "noisy"]
    over = suite.eval_overrides({"reward.terminate_height_range_m": [0.8, 1.45]})
    assert over == (("reward.terminate_height_range_m", (0.8, 1.45)),)
    default = suite.env_config_for(_Policy, "noisy", noisy)
    changed = suite.env_config_for(_Policy, "noisy", noisy, overrides=over)
    assert default.reward.terminate_height_range_m == (0.75, 1.25)        # the paper's band, the training one
    assert changed.reward.terminate_height_range_m == (0.8, 1.45)
    assert changed.reward.speed_weight == default.reward.speed_weight == 0.6
    assert changed.terrain.kind == "noisy" and changed.episode_length_s == default.episode_length_s
    # a torso 1.3 m above the terrain under it ends the episode under the paper's band, not under the authors'
    high = rewards.TERMINATION_CAUSES.index("high")
    assert int(rewards.termination_cause(1.3, 0.0, True, default.reward)) == high
    assert int(rewards.termination_cause(1.3, 0.0, True, changed.reward)) == 0
    assert suite.override_tag(over) == " [eval reward.terminate_height_range_m=[0.8,1.45]]"
    assert suite.override_tag(()) == ""
    for bad, named in (({"terrain.kind": "plane"}, "terrain.kind"), ({"solver.loop": "fixed"}, "solver.loop")):
        with pytest.raises(ValueError, match=named.replace(".", r"\.")):
            suite.eval_overrides(bad)
    with pytest.raises(ValueError, match="no_such_field"):
        suite.eval_overrides({"reward.no_such_field": 1})
    assert eval_cli.main(["--env-override", "episode_length_s=3", "--untrained", "config1"]) == 2
    assert "episode_length_s" in capsys.readouterr().err


def test_gl_backend_only_for_rendering_and_egl_only_where_found():
    import eval as eval_cli
    assert eval_cli.gl_backend(("velocity", "noisy"), gpu=True, egl_found=False) is None
    assert eval_cli.gl_backend(("noisy",), gpu=True, egl_found=True) is None
    assert eval_cli.gl_backend(("videos",), gpu=True, egl_found=True) == "egl"
    assert eval_cli.gl_backend(("videos",), gpu=True, egl_found=False) == "osmesa"
    assert eval_cli.gl_backend(("joints", "videos"), gpu=False, egl_found=True) == "osmesa"


# ----------------------------------------------------------------------------------- end to end
# max_batch=2: every demo runs through 2 slots, so finished trials hand their slot to pending ones (refills)
TINY = dict(quick=True, trials=1, segment_steps=25, progress=False, max_batch=2)


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    """A tiny grid of every demo, for a policy restored from a checkpoint written here (untrained weights: no
    trained checkpoint is needed or claimed)."""
    import jax
    from mjx_biped.eval import policy as P
    from mjx_biped.eval import suite
    from mjx_biped.ppo import checkpoint as ckpt_lib
    root = tmp_path_factory.mktemp("eval")
    src = P.untrained("config1", seed=3)
    meta = {"train_config": src.config.to_dict(), "observation_size": src.nets.observation_size,
            "action_size": src.nets.action_size}          # what mjx_biped.ppo.trainer.checkpoint_meta writes
    ckpt_lib.save(root / "run" / "checkpoints", 7, {"params": src.params, "normalizer": {
        "mean": src.normalizer.mean, "std": src.normalizer.std}}, meta)
    pol = P.load(root / "run")
    demos = tuple(d for d in D.DEMOS)
    # merge_table: velocity, rotation and noisy share one pool on the noisy-planes env (the GPU default)
    ev = suite.Evaluator(suite.EvalConfig(demos=demos, merge_table="all", **TINY), log=lambda *a: None)
    # shorten every demo so the CPU test stays small (the grids keep their quick shapes)
    import dataclasses
    ev.demos = [dataclasses.replace(d, duration_s=min(d.duration_s, 1.5), warmup_s=min(d.warmup_s, 0.5))
                for d in ev.demos]
    res = ev.evaluate(pol, root / "out")
    return {"src": src, "pol": pol, "ev": ev, "res": res, "root": root, "jax": jax}


def test_checkpoint_round_trip(evaluated):
    import jax
    src, pol = evaluated["src"], evaluated["pol"]
    assert pol.step == 7 and pol.config.name == "config1"
    for a, b in zip(jax.tree.leaves(src.params), jax.tree.leaves(pol.params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_tiny_grid_every_cell_evaluated(evaluated):
    res, ev = evaluated["res"], evaluated["ev"]
    by = {d.name: d for d in ev.demos}
    assert set(by) <= set(res)
    v = res["velocity"]["arrays"]
    assert v["trial_speed_mps"].shape == by["velocity"].shape and np.isfinite(v["trial_speed_mps"]).all()
    r = res["rotation"]["arrays"]
    assert r["trial_success"].shape == by["rotation"].shape
    n = res["noisy"]["arrays"]
    assert n["trial_range_m"].shape == by["noisy"].shape
    assert np.all((n["trial_range_m"] >= 0) & (n["trial_range_m"] <= M.RANGE_CAP_M))
    assert 0.0 <= res["rotation"]["scalars"]["success_rotation"] <= 1.0
    for k in ("success_NP0", "success_NP1", "range_NP0", "range_NP1", "fell_NP0", "fell_NP1"):
        assert math.isfinite(res["noisy"]["scalars"][k])
    # the environment names a rule for every fall and for nothing else
    np.testing.assert_array_equal(n["trial_fall_cause"] > 0, n["trial_fell"])
    assert n["fall_cause_counts_NP0"].sum() + n["fall_cause_counts_NP1"].sum() == n["trial_fell"].sum()
    t = res["tracking"]["arrays"]
    assert t["speed_cmd_mps"].shape[1] == by["tracking"].n_steps(DT) + 1
    np.testing.assert_allclose(t["speed_cmd_mps"][0, 0], D.tracking_profile()[0], atol=1e-6)
    assert res["videos_plane"]["arrays"]["qpos"].shape == (2, by["videos_plane"].n_steps(DT) + 1, 9)
    # one batch size per environment: all plane demos shared one compilation; the Table-1 demos one pool
    sizes = res["_meta"]["grid_sizes"]
    assert len({sizes[d.name]["batch"] for d in ev.demos if d.terrain == "plane"}) == 1
    assert {sizes[n]["pool"] for n in D.TABLE_DEMOS} == {"velocity+rotation+noisy"}
    assert res["velocity"]["grid"]["environment"] == "noisy" and res["tracking"]["grid"]["environment"] == "plane"
    assert res["_meta"]["pools"]["velocity+rotation+noisy"]["trials"] == sum(by[n].size for n in D.TABLE_DEMOS)
    # the table and figures build from these results
    out = evaluated["root"] / "report"
    assert res["walk"]["arrays"]["trial_success"].shape == by["walk"].shape
    assert not res["walk"]["scalars"]["walk_pass"]            # 1.5 s (shortened) cannot cover 10 m
    assert res["walk"]["scalars"]["walk_imitation_applies"] is True      # config1: full imitation reward
    j = res["joints"]
    assert j["arrays"]["q_mean_rad"].shape == (3, M.N_PHASE_BINS, 7) and list(j["arrays"]["speed_mps"]) == [0.6, 1.2, 1.8]
    assert {f"ref_knee_rmse_deg_{v}mps" for v in (0.6, 1.2, 1.8)} <= set(j["scalars"])
    md, _ = R.write_table1({"tiny": res}, out)
    assert "| tiny | 0.000 |" in md.read_text()
    figs = R.write_figures({"tiny": res}, out / "figures")
    assert len(figs) == 9 and all(f.stat().st_size > 0 for f in figs)
    from mjx_biped.eval import html_report
    page = html_report.write(out).read_text()
    assert page.count('<img alt="figures/') == 9 and "| tiny |" not in page and "<td>tiny</td>" in page
    from mjx_biped.eval import suite
    back = suite.load_results(evaluated["root"] / "out")
    np.testing.assert_array_equal(back["noisy"]["arrays"]["trial_range_m"], n["trial_range_m"])


def test_combine_rebuilds_table1_from_stored_results(evaluated, tmp_path, capsys):
    """Stored results of one policy read twice (as from two eval.py runs) make two rows with unique labels and one
    mean row; the stored values come back unchanged; a folder without results is named in the error."""
    from mjx_biped.eval import combine, suite
    stored = evaluated["root"] / "out"
    assert combine.main([str(tmp_path / "t"), str(stored), str(stored)]) == 0
    label = suite.load_results(stored)["_meta"]["policy"]
    rows = list(csv.DictReader((tmp_path / "t" / "table1.csv").open()))
    ours = [r for r in rows if r["kind"] == "ours"]
    assert [r["row"] for r in ours] == [f"{label} (quick grid)", f"{label} #2 (quick grid)"]
    assert ours[0]["velocity_mse"] == ours[1]["velocity_mse"]
    assert sum(r["kind"] == "ours (mean over seeds)" for r in rows) == 1
    assert (tmp_path / "t" / "report.html").is_file() and (tmp_path / "t" / "figures" / "velocity.png").is_file()
    assert combine.main([str(tmp_path / "u"), str(tmp_path / "t" / "figures")]) == 1
    assert "results.json" in capsys.readouterr().err


def test_an_evaluation_stopped_part_way_keeps_the_pools_it_finished(evaluated, tmp_path, monkeypatch, capsys):
    """A failure in the second pool (as a timeout would stop it) leaves the first pool's demos on disk, marked
    partial, with the values of the complete evaluation (the fixture's compiled rollouts, the same seed); the
    walk test, whose verdict needs the joints demo, is not written before the end."""
    from mjx_biped.eval import rollout as ro_lib
    from mjx_biped.eval import suite
    ev, first = evaluated["ev"], []
    real = ro_lib.Rollout.run_many

    def stop_after_one_pool(self, group, *a, **k):
        if first:
            raise RuntimeError("stopped in the second pool (test)")
        first.extend(d.name for d in group)
        return real(self, group, *a, **k)
    monkeypatch.setattr(ro_lib.Rollout, "run_many", stop_after_one_pool)
    with pytest.raises(RuntimeError, match="second pool"):
        ev.evaluate(evaluated["pol"], tmp_path / "out")
    got = suite.load_results(tmp_path / "out")
    assert got["_meta"]["partial"] is True
    demos = {k for k in got if k != "_meta"}
    assert demos == set(first) - {"walk"} and demos and len(demos) < len(ev.demos)
    for name in demos:
        for k, v in evaluated["res"][name]["scalars"].items():
            assert got[name]["scalars"][k] == pytest.approx(v, abs=1e-6, nan_ok=True), (name, k)
    # the complete evaluation's file has no partial mark; combine builds a table from the partial one and says so
    assert "partial" not in suite.load_results(evaluated["root"] / "out")["_meta"]
    from mjx_biped.eval import combine
    assert combine.main([str(tmp_path / "t"), str(tmp_path / "out")]) == 0
    assert "partial result" in capsys.readouterr().err and (tmp_path / "t" / "table1.md").is_file()


def test_combine_merges_one_policy_evaluated_in_parts(evaluated, tmp_path):
    """The stored results split as by two eval.py runs of one checkpoint - Table 1's demos in one folder, the
    joints and walk demos in another - make one policy holding both parts' stored values (its Table-1 and
    imitation columns in one row); a part of another policy (other fingerprint) and a part repeating a demo
    stay apart."""
    import json
    import shutil
    from mjx_biped.eval import combine, report, suite
    stored = evaluated["root"] / "out"
    whole = suite.load_results(stored)
    assert whole["_meta"]["fingerprint"] == evaluated["pol"].fingerprint() == evaluated["src"].fingerprint()

    def part(name, demos, fingerprint=None, env_overrides=None):
        d = tmp_path / name
        shutil.copytree(stored, d)
        doc = json.loads((d / "results.json").read_text())
        doc["demos"] = {k: v for k, v in doc["demos"].items() if k in demos}
        doc["fingerprint"] = fingerprint or doc["fingerprint"]
        if env_overrides is not None:
            doc["eval_config"]["env_overrides"] = env_overrides
        (d / "results.json").write_text(json.dumps(doc))
        return d

    table, rest = part("gpu", D.TABLE_DEMOS), part("cpu", ("joints", "walk"))
    (res,) = combine.load_all([rest, table]).values()
    assert set(D.TABLE_DEMOS) | {"joints", "walk"} == {k for k in res if not k.startswith("_")}
    assert [p["demos"] for p in res["_meta"]["merged_from"]] == [sorted(D.TABLE_DEMOS), ["joints", "walk"]]
    assert res["_meta"]["eval_config"] == whole["_meta"]["eval_config"]
    for k in set(D.TABLE_DEMOS) | {"joints", "walk"}:
        np.testing.assert_equal(res[k]["scalars"], whole[k]["scalars"])
        np.testing.assert_equal(res[k]["arrays"], whole[k]["arrays"])
    np.testing.assert_equal(report.row_values(res), report.row_values(whole))
    assert np.isfinite(report.row_values(res)["velocity_mse"]) and "walk_success" in res["walk"]["scalars"]
    other = part("other", ("joints", "walk"), fingerprint="0" * 64)
    assert len(combine.load_all([table, rest, other])) == 2
    assert len(combine.load_all([table, rest, table])) == 2
    # the same weights evaluated under another rule (eval.py --env-override) are not a part of this evaluation
    authors_rule = part("authors_rule", ("joints", "walk"),
                        env_overrides=[["reward.terminate_height_range_m", [0.8, 1.45]]])
    assert len(combine.load_all([table, authors_rule])) == 2
    assert len(combine.load_all([table, rest])) == 1


def test_commands_reach_each_trial_and_slots_do_not_matter(evaluated):
    """Through 2 refilled slots, the commanded-speed trace of every trial equals its grid value, and running
    every trial to the end (no early stop: another slot assignment) gives the same traces up to each fall."""
    ev, pol = evaluated["ev"], evaluated["pol"]
    (d,) = [x for x in ev.demos if x.name == "velocity"]
    ro = next(v for k, v in ev._rollouts.items() if "\"kind\": \"plane\"" in k[0])
    a = ro.run(d, pol, batch=2, early_stop=True)
    b = ro.run(d, pol, batch=2, early_stop=False)
    assert a["batch"] == 2 and d.size > 2
    np.testing.assert_allclose(a["speed_cmd_mps"][:, 0], d.cell_values()["speed_mps"], atol=1e-6)
    np.testing.assert_allclose(a["speed_cmd_mps"][:, -1], d.cell_values()["speed_mps"], atol=1e-6)
    fall = M.fall_step(a["terminated"])
    np.testing.assert_array_equal(fall, M.fall_step(b["terminated"]))
    for i, f in enumerate(fall):
        np.testing.assert_allclose(a["x_m"][i, :min(f, d.n_steps(DT)) + 1], b["x_m"][i, :min(f, d.n_steps(DT)) + 1],
                                   atol=1e-6)
    assert a["env_steps"] <= b["env_steps"] and b["trial_steps"] == d.size * d.n_steps(DT)


def test_merged_pool_shrinks_and_matches_the_refilled_slots(evaluated):
    """The Table-1 pool run as one batch that shrinks as trials finish (15 -> 10 -> ... slots; `--shrink on`)
    gives every trial the traces the fixture's 2 refilled slots gave it, up to each fall (float32 round-off
    of other batch sizes aside), and simulates fewer slot steps than a batch that does not shrink."""
    ev, pol, res = evaluated["ev"], evaluated["pol"], evaluated["res"]
    group = [d for d in ev.demos if d.name in D.TABLE_DEMOS]
    ro = next(v for k, v in ev._rollouts.items() if "\"kind\": \"noisy\"" in k[0])
    tr = ro.run_many(group, pol, early_stop=True, shrink=True, min_batch=8)     # untrained: trials fall
    n = sum(d.size for d in group)
    assert tr["noisy"]["batches"][0] == n and len(tr["noisy"]["batches"]) >= 2
    assert tr["noisy"]["env_steps"] < n * max(d.n_steps(DT) for d in group)
    assert tr["velocity"]["x_m"].shape == (group[0].size, group[0].n_steps(DT) + 1)
    for d in group:
        assert 0 < tr[d.name]["trial_steps"] <= d.size * d.n_steps(DT)
        summ = d.summarise(tr[d.name], DT)
        for k, v in summ["scalars"].items():
            assert v == pytest.approx(res[d.name]["scalars"][k], abs=1e-3, nan_ok=True), (d.name, k)
    np.testing.assert_allclose(tr["noisy"]["speed_cmd_mps"][:, 0], group[2].cell_values()["speed_mps"], atol=1e-6)
    np.testing.assert_allclose(tr["rotation"]["speed_cmd_mps"][:, -1], group[1].cell_values()["speed_mps"], atol=1e-6)


def test_many_policies_in_one_batch_give_each_its_own_results(evaluated):
    """Three policies - the fixture's checkpoint, another seed, and a no-reference policy (its environment
    differs only in member-data fields: reference switch, imitation reward) - run as ONE batch give each the
    traces and results of its own run (the fixture's compiled rollout; the no-reference environment's own);
    an LSTM policy is put in a batch of its own."""
    from mjx_biped.env.biped import BipedEnv
    from mjx_biped.eval import policy as P
    from mjx_biped.eval import rollout as ro_lib
    from mjx_biped.eval import suite
    ev = evaluated["ev"]
    pols = [evaluated["pol"], P.untrained("config1", seed=5), P.untrained("noref", seed=1)]
    assert suite.batch_groups(pols + [P.untrained("config2", seed=0)]) == [[0, 1, 2], [3]]
    env = next(e for k, e in ev._envs.items() if "\"kind\": \"plane\"" in k)
    ro_one = next(v for k, v in ev._rollouts.items() if "\"kind\": \"plane\"" in k[0])   # compiled, batch 2
    switches = ("reward.imitation_reward", "reference_in_observation")
    ecfgs = [env.config.replace({k: v for k, v in p.env_overrides.items() if k in switches}) for p in pols]
    varying = suite.varying_fields(ecfgs)
    assert varying == switches
    values = suite.member_values(ecfgs, varying)
    (d,) = [x for x in ev.demos if x.name == "velocity"]
    noref_env = BipedEnv(ecfgs[2])
    # the batch of three and the no-reference policy alone are two new programs: they compile (and run) at once,
    # on two threads (XLA compiles without holding the GIL)
    with ThreadPoolExecutor(max_workers=2) as pool:
        many = pool.submit(ro_lib.Rollout(env, pols[0], ev.config.segment_steps, varying=varying).run_many,
                           [d], pols, batch=2, values=values)
        noref = pool.submit(ro_lib.Rollout(noref_env, pols[2], ev.config.segment_steps).run, d, pols[2], batch=2)
        many, noref = many.result(), noref.result()
    alone = [ro_one.run(d, pols[0], batch=2), ro_one.run(d, pols[1], batch=2), noref]
    for got, want in zip(many, alone):
        got = got["velocity"]
        assert got["policies"] == 3 and got["trial_steps"] == want["trial_steps"]
        fall = M.fall_step(want["terminated"])
        np.testing.assert_array_equal(M.fall_step(got["terminated"]), fall)
        for i, f in enumerate(fall):
            stop = min(f, d.n_steps(DT)) + 1
            np.testing.assert_allclose(got["x_m"][i, :stop], want["x_m"][i, :stop], atol=1e-5)
        a, b = d.summarise(got, DT), d.summarise(want, DT)
        for k, v in b["scalars"].items():
            assert a["scalars"][k] == pytest.approx(v, abs=1e-4, nan_ok=True), k
    # the policies differ (so the comparison above could fail)
    assert np.abs(many[0]["velocity"]["x_m"] - many[2]["velocity"]["x_m"]).max() > 1e-3


def test_an_lstm_policy_keeps_its_hidden_state_across_segments(evaluated):
    """Evaluation carries a recurrent policy's hidden state through a whole trial: run as segments of 4
    control steps, the traces equal an explicit step-by-step loop that carries the state through all 12 steps;
    zeroing the state every 4 steps (at the segment boundaries) changes them (the state matters)."""
    import jax
    import jax.numpy as jnp
    from mjx_biped.eval import policy as P
    from mjx_biped.eval import rollout as ro_lib
    ev = evaluated["ev"]
    env = next(e for k, e in ev._envs.items() if "\"kind\": \"plane\"" in k)
    pol = P.untrained("config2", seed=2)
    (d,) = [x for x in ev.demos if x.name == "velocity"]
    d = dataclasses.replace(d, duration_s=0.12, warmup_s=0.0)            # 12 control steps
    # the evaluation's rollout on a thread while the loop by hand below compiles its own programs (XLA compiles
    # without holding the GIL)
    with ThreadPoolExecutor(max_workers=1) as pool:
        evaluated_run = pool.submit(ro_lib.Rollout(env, pol, segment_steps=4).run, d, pol, batch=4)
        # the same trials by hand: trial i starts from fold_in(PRNGKey(0), i) with its grid cell's command
        cells = d.reset_params(env.config.command.knots)
        keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(0), i))(jnp.arange(d.size))
        # jitted: an eager vmapped reset costs more than its compilation, and its output's arrays would make the
        # jitted step below compile a second time for the state it returns
        state = jax.jit(jax.vmap(lambda k, s, r, t, m: env.reset(k, speed_profile_mps=s, ramp_rad=r, terrain_id=t,
                                                                 terrain_amplitude_m=m)))(
            keys, *(jnp.asarray(cells[k]) for k in ro_lib.RESET_KEYS))
        apply, step = jax.jit(pol.apply_fn()), jax.jit(jax.vmap(env.step))
        by_hand = {}
        for zero_every in (None, 4):
            st, carry, x = state, pol.nets.initial_carry(d.size), [np.asarray(state.metrics["x_m"])]
            for t in range(12):
                first = jnp.full((d.size,), 1.0 if t == 0 or (zero_every and t % zero_every == 0) else 0.0)
                carry, action = apply(pol.normalizer, pol.params, carry, st.obs, first)
                st = step(st, action)
                x.append(np.asarray(st.metrics["x_m"]))
            by_hand[zero_every] = np.stack(x, axis=1)
        a = evaluated_run.result()
    np.testing.assert_allclose(a["x_m"], by_hand[None], atol=1e-6)
    assert np.abs(a["x_m"] - by_hand[4]).max() > 1e-6


def test_shrink_ladder_and_pools():
    from mjx_biped.eval import suite
    from mjx_biped.eval.rollout import shrink_ladder
    assert shrink_ladder(5935) == (5935, 3968, 2688, 1792, 1216, 832, 576)
    assert shrink_ladder(5935, 256) == (5935, 3968, 2688, 1792, 1216, 832, 576, 384, 256)
    assert shrink_ladder(128) == (128,) and shrink_ladder(15, 2) == (15, 10, 7, 5, 4, 3, 2)
    with pytest.raises(ValueError, match="factor"):
        shrink_ladder(10, 2, factor=1.0)
    full = D.make_demos()
    pools = suite.plan(full, merge_table="all")
    assert [(t, suite.pool_name(g)) for t, g in pools][:2] == [("noisy", "velocity+rotation+noisy"), ("plane", "tracking")]
    assert sum(len(g) for _, g in pools) == len(full)
    assert suite.batch_sizes(pools)["velocity+rotation+noisy"] == 205 + 930 + 4800
    by_terrain = suite.plan(full, merge_table="terrain")
    assert [(t, suite.pool_name(g)) for t, g in by_terrain][:3] == [
        ("plane", "velocity+rotation"), ("noisy", "noisy"), ("plane", "tracking")]
    assert sorted(d.name for _, g in by_terrain for d in g) == sorted(d.name for d in full)
    assert suite.batch_sizes(by_terrain)["velocity+rotation"] == 205 + 930
    assert [suite.pool_name(g) for _, g in suite.plan(full)] == [d.name for d in full]
    for merge in ("all", "terrain"):
        assert [suite.pool_name(g) for _, g in suite.plan(D.make_demos(("noisy", "walk")), merge)] == ["noisy", "walk", "joints"]
    with pytest.raises(ValueError, match="merge_table='on'"):
        suite.plan(full, "on")
    cpu = suite.EvalConfig().resolved("cpu")
    gpu = suite.EvalConfig().resolved("gpu")
    assert (cpu.merge_table, cpu.cholesky, gpu.merge_table, gpu.cholesky) == ("off", "xla", "all", "unrolled")
    assert cpu.shrink is False and gpu.shrink is True
    assert cpu.max_batch == suite.CPU_MAX_BATCH and gpu.max_batch is None
    assert suite.EvalConfig(max_batch=64).resolved("cpu").max_batch == 64
    assert suite.EvalConfig(shrink=False).resolved("gpu").shrink is False
    assert suite.EvalConfig(cholesky="xla").resolved("gpu").cholesky == "xla"
    assert suite.EvalConfig(noisy_contact="hfield").resolved("gpu").merge_table == "terrain"
    with pytest.raises(ValueError, match="noisy_contact='planes'"):
        suite.EvalConfig(noisy_contact="hfield", merge_table="all").resolved("gpu")
    with pytest.raises(ValueError, match="merge_table=True"):
        suite.EvalConfig(merge_table=True).resolved("gpu")


def test_video_frames_have_the_requested_size(evaluated, tmp_path):
    import imageio.v2 as imageio
    from mjx_biped.eval import video
    qpos = evaluated["res"]["videos_noisy"]["arrays"]["qpos"][0]
    path, n = video.write_walk(tmp_path / "walk.mp4", qpos[:40], plane="NP0", resolution_m=0.5,
                               amplitude_m=0.05, height=48, width=64, frame_every=4)
    assert n == 10
    frames = [f for f in imageio.get_reader(path)]
    assert len(frames) == n and frames[0].shape == (48, 64, 3)
    frame = next(video.render_frames(video.terrain_model(ramp_deg=5.0), qpos[:1], height=48, width=64))
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8 and frame.std() > 0
    with pytest.raises(ValueError, match="even"):
        next(video.render_frames(video.terrain_model(), qpos[:1], height=47, width=64))


# ------------------------------------------------------------------------------------ shipped checkpoints
def test_every_shipped_checkpoint_loads_with_its_run_record():
    """Each directory of assets/checkpoints/ restores as a biped policy of a known configuration, carries its
    training record (config, provenance, metrics, curve) and maps observations to finite actions in [-1, 1]."""
    import jax
    import jax.numpy as jnp

    from mjx_biped.eval import policy as P
    from mjx_biped.ppo.configs import CONFIGS, split_variant

    found = P.find_checkpoints()
    assert len(found) >= 2, found
    obs = jax.random.normal(jax.random.PRNGKey(0), (4, 55))
    for path in found:
        pol = P.load(path)
        # a configuration of the paper, or a variant of one with environment overrides of its own
        assert split_variant(pol.config.name)[0] in CONFIGS, (path, pol.config.name)
        for f in ("config.json", "run.json", "metrics.csv", "training_curve.png"):
            assert (path / f).is_file(), (path, f)
        carry = pol.nets.initial_carry(4)
        _, action = pol.apply_fn()(pol.normalizer, pol.params, carry, obs, jnp.ones(4))
        a = np.asarray(action)
        assert a.shape == (4, pol.nets.action_size) and np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0), path
