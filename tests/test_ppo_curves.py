"""Training-curve plot from a metrics CSV in the trainer's format."""

import csv
import gzip

import numpy as np
import pytest

from mjx_biped.ppo import curves


def test_curves_from_metrics_csv(tmp_path):
    keys = ["update", "env_steps", "episode/reward", "episode/length", "episode/speed_error_mps",
            "step/reward/alive", "step/reward/torque"]
    with (tmp_path / "metrics.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(keys)
        for i in range(1, 6):
            w.writerow([i, 5120 * i, -100 + 10 * i, 30 * i, 1.0 / i, 0.1 * i, ""])
    m = curves.read_metrics(tmp_path)
    np.testing.assert_array_equal(m["env_steps"], 5120 * np.arange(1, 6))
    assert np.isnan(m["step/reward/torque"]).all()  # empty cells read as NaN
    out = curves.plot_curves(tmp_path)
    assert out.is_file() and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(FileNotFoundError, match="metrics.csv"):
        curves.read_metrics(tmp_path / "nope")
    both = curves.plot_comparison([tmp_path, tmp_path], ["a", "b"], tmp_path / "cmp.png")
    assert both.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="one label per run"):
        curves.plot_comparison([tmp_path, tmp_path], ["a"], tmp_path / "cmp.png")
    with pytest.raises(FileNotFoundError, match="config.json"):   # the kernels need the run's weights
        curves.plot_comparison([tmp_path], ["a"], tmp_path / "upd.png", panels=curves.IMITATION_PANELS)
    with pytest.raises(ValueError, match="x='time'"):
        curves.plot_comparison([tmp_path], ["a"], tmp_path / "cmp.png", x="time")


def test_reward_terms_are_drawn_with_the_sign_they_enter_the_reward(tmp_path, monkeypatch):
    keys = ["update", "env_steps", "step/reward/alive", "step/reward/torque", "step/reward/speed"]
    with (tmp_path / "metrics.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(keys)
        for i in range(1, 4):
            w.writerow([i, 100 * i, 0.5, 0.02 * i, 0.3])
    figs = []
    monkeypatch.setattr(curves, "_save", lambda fig, out: figs.append(fig) or out)
    curves.plot_curves(tmp_path)
    lines = {ln.get_label(): ln.get_ydata() for ln in figs[0].axes[-1].get_lines()}
    np.testing.assert_allclose(lines["-torque (penalty)"], [-0.02, -0.04, -0.06])
    np.testing.assert_allclose(lines["speed"], [0.3] * 3)
    assert any(label.startswith("alive (") and "termination" in label for label in lines)


def test_imitation_kernels_divide_by_each_runs_own_weights(tmp_path):
    """Two runs with different ankle weights: the plotted kernel is the logged term over that run's weight, the
    tail mean is over the last 10 % of updates, and a gzipped metrics file reads like a plain one."""
    from mjx_biped.ppo import configs, runlog
    keys = ["update", "env_steps", "entropy", "episode/speed_error_mps"] + [
        f"step/reward/imitation_{j}_pos" for j in curves.JOINT_KINDS]
    runs = {"paper": (0.25, tmp_path / "paper"), "aw05": (0.5, tmp_path / "aw05")}
    for name, (ankle_w, d) in runs.items():
        over = {"reward.imitation_pos_weights": [0.75, 0.75, ankle_w]}
        runlog.write_config(d, configs.make_config("config1", preset="cpu-smoke", env_overrides=over))
        with gzip.open(d / "metrics.csv.gz", "wt", newline="") as f:
            w = csv.writer(f)
            w.writerow(keys)
            for i in range(1, 21):   # the ankle's kernel is 0.02 i in both runs, so the logged term is w * 0.02 i
                w.writerow([i, 100 * i, 1.0, 0.1, 0.6, 0.3, ankle_w * 0.02 * i])
    assert curves.imitation_pos_weights(runs["aw05"][1]) == (0.75, 0.75, 0.5)
    for ankle_w, d in runs.values():
        m = curves.add_kernels(curves.read_metrics(d), d)
        np.testing.assert_allclose(m["kernel/ankle"], 0.02 * np.arange(1, 21))
        np.testing.assert_allclose(m["kernel/hip"], 0.8)
        tail = curves.tail_means(m, ["kernel/ankle", "kernel/knee"])
        np.testing.assert_allclose(tail["kernel/ankle"], 0.02 * 19.5)   # updates 19 and 20
        np.testing.assert_allclose(tail["kernel/knee"], 0.4)
    out = curves.plot_comparison([d for _, d in runs.values()], list(runs), tmp_path / "k.png",
                                 panels=curves.PANELS + curves.IMITATION_PANELS, smooth=5)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_running_mean_against_a_loop():
    y = np.array([1.0, np.nan, 3.0, 4.0, 8.0, np.nan, 2.0])
    expected = [np.nanmean(y[max(0, i - 2):i + 1]) for i in range(len(y))]
    np.testing.assert_allclose(curves.running_mean(y, 3), expected)
    np.testing.assert_array_equal(curves.running_mean(y, 1), y)


def test_default_labels_are_the_shortest_endings_that_differ(tmp_path):
    a, b, c = tmp_path / "aw05" / "seed0", tmp_path / "hk125" / "seed0", tmp_path / "hk125" / "seed1"
    assert curves.default_labels([a, b, c]) == ["aw05/seed0", "hk125/seed0", "hk125/seed1"]
    assert curves.default_labels([b, c]) == ["seed0", "seed1"]
