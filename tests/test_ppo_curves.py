"""Training-curve plot from a metrics CSV in the trainer's format."""

import csv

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
    by_update = curves.plot_comparison([tmp_path], ["a"], tmp_path / "upd.png", x="update",
                                       panels=curves.PANELS + curves.IMITATION_PANELS)
    assert by_update.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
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
