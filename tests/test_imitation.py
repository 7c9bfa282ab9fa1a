"""Imitation metrics on hand-made joint trajectories: a known offset gives the known RMSE, a phase shift is not
hidden by the binning, falls and the warm-up are left out, torso pitch statistics, and the walk test's
imitation criterion (which configurations it applies to, which values fail it)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mjx_biped.eval import demos as D
from mjx_biped.eval import imitation
from mjx_biped.eval import metrics as M

DT = 0.01
PERIOD_S = 1.1


def ref_fn(speed_mps, phase):
    """A hand-made reference: six sinusoids (rad) of different amplitudes and phases, independent of the
    generator; the left leg half a cycle after the right."""
    ph = np.asarray(phase, float)[..., None]
    amp = np.array([0.4, 0.6, 0.2])
    off = np.array([0.1, -0.5, 0.05])
    right = off + amp * np.sin(2 * np.pi * ph + np.array([0.0, 1.0, 2.0]))
    left = off + amp * np.sin(2 * np.pi * (ph + 0.5) + np.array([0.0, 1.0, 2.0]))
    return np.concatenate([right, left], axis=-1) * (1.0 + 0.1 * speed_mps)


def data_fn(speed_mps):
    samples = ref_fn(speed_mps, np.arange(32) / 32)
    return samples, np.zeros_like(samples), np.full(5, speed_mps)


def traces(n_trials=2, T=600, speed=1.2, shift=0.0, offset_rad=None, pitch_rad=0.0, fall=None):
    """Trials walking exactly the reference delayed by ``shift`` cycles, plus ``offset_rad [6]``."""
    t = np.arange(T + 1) * DT
    phase = np.mod(t / PERIOD_S + np.arange(n_trials)[:, None] * 0.37, 1.0)           # [N, T + 1]
    q = ref_fn(speed, phase - shift) + (0.0 if offset_rad is None else np.asarray(offset_rad))
    pitch = np.broadcast_to(np.asarray(pitch_rad, float), phase.shape)
    q7 = np.concatenate([pitch[..., None], q], axis=-1)
    term = np.zeros_like(phase)
    if fall is not None:
        term[0, fall:] = 1.0
    return q7, phase, term, np.full(n_trials, speed)


def summary(q7, phase, term, speeds, warmup=100):
    return imitation.summarise(q7, phase, term, speeds, warmup, ref_fn, data_fn=data_fn)


def test_exact_imitation_gives_zero_error():
    s = summary(*traces())["scalars"]
    for kind in M.LEG_JOINT_KINDS:
        for what in ("ref", "data", "step"):
            assert s[f"{what}_{kind}_rmse_deg_1.2mps"] < 1e-3, (what, kind)


def test_known_offset_gives_known_rmse():
    off = np.radians([2.0, -3.0, 0.0, 4.0, 1.0, 6.0])       # right hip, knee, ankle, left hip, knee, ankle
    s = summary(*traces(offset_rad=off))["scalars"]
    assert s["ref_hip_rmse_deg_1.2mps"] == pytest.approx((2 + 4) / 2, abs=1e-3)
    assert s["ref_knee_rmse_deg_1.2mps"] == pytest.approx((3 + 1) / 2, abs=1e-3)
    assert s["ref_ankle_rmse_deg_1.2mps"] == pytest.approx((0 + 6) / 2, abs=1e-3)
    assert s["step_knee_rmse_deg_1.2mps"] == pytest.approx(2.0, abs=1e-3)


def test_a_phase_shift_is_not_hidden_by_binning():
    """A gait that follows the reference a tenth of a cycle late has the shape of the reference, and a binning by
    its own phase would hide the lag; binned by the reference's phase it shows as the RMSE between the reference
    and its shifted copy."""
    shift = 0.1
    s = summary(*traces(shift=shift))["scalars"]
    c = M.bin_centres()
    want = M.rmse_deg(ref_fn(1.2, c - shift), ref_fn(1.2, c))                          # per joint, [6]
    assert want.min() > 5.0
    for i, kind in enumerate(M.LEG_JOINT_KINDS):
        # the binned mean of a smooth curve over a bin of 1/50 cycle: within 0.2 deg of the curve at the centre
        assert s[f"ref_{kind}_rmse_deg_1.2mps"] == pytest.approx((want[i] + want[3 + i]) / 2, abs=0.2)


def test_steps_after_a_fall_and_during_the_warmup_are_left_out():
    q7, phase, term, speeds = traces(n_trials=2, fall=300)
    q7[0, 300:, 1:] += 1.0                 # after its fall trial 0 is far off: ignored
    q7[:, :100, 1:] -= 1.0                 # so is the warm-up
    s = summary(q7, phase, term, speeds)["scalars"]
    assert s["ref_knee_rmse_deg_1.2mps"] < 0.05 and s["step_knee_rmse_deg_1.2mps"] < 0.05
    assert s["imitation_steps_1.2mps"] == (300 - 100) + (601 - 100)


def test_torso_pitch_statistics():
    T = 600
    pitch = np.radians(np.where(np.arange(T + 1) % 2 == 0, -10.0, 4.0))      # alternate -10 and +4 deg
    s = summary(*traces(n_trials=1, T=T, pitch_rad=pitch))["scalars"]
    assert s["torso_pitch_peak_abs_deg_1.2mps"] == pytest.approx(10.0)
    assert s["torso_pitch_mean_abs_deg_1.2mps"] == pytest.approx(7.0, abs=0.05)
    assert s["torso_pitch_mean_deg_1.2mps"] == pytest.approx(-3.0, abs=0.05)


def test_speeds_are_summarised_separately():
    a, b = traces(speed=0.6), traces(speed=1.8, offset_rad=np.radians([0, 5, 0, 0, 5, 0]))
    s = summary(*(np.concatenate([x, y]) for x, y in zip(a, b)))
    assert list(s["arrays"]["speed_mps"]) == [0.6, 1.8] and s["arrays"]["q_mean_rad"].shape == (2, M.N_PHASE_BINS, 7)
    assert s["scalars"]["ref_knee_rmse_deg_0.6mps"] < 0.05
    assert s["scalars"]["ref_knee_rmse_deg_1.8mps"] == pytest.approx(5.0, abs=1e-3)


def test_phase_binned_against_a_loop():
    rng = np.random.default_rng(0)
    v = rng.normal(size=(3, 40, 2))
    ph = rng.uniform(size=(3, 40))
    ok = rng.uniform(size=(3, 40)) > 0.3
    mean, sd, count = M.phase_binned(v, ph, ok, n_bins=4)
    for k in range(4):
        sel = v[ok & (np.minimum((ph * 4).astype(int), 3) == k)]
        assert count[k] == len(sel)
        np.testing.assert_allclose(mean[k], sel.mean(0))
        np.testing.assert_allclose(sd[k], sel.std(0), atol=1e-9)
    with pytest.raises(ValueError, match=r"\[N, T \+ 1, J\]"):
        M.phase_binned(v[..., 0], ph, ok)


def test_bad_input_is_named():
    q7, phase, term, speeds = traces()
    with pytest.raises(ValueError, match="q7"):
        imitation.summarise(q7[..., :6], phase, term, speeds, 100, ref_fn, data_fn=data_fn)
    with pytest.raises(ValueError, match="6 leg-joint values"):
        M.leg_kinds(np.zeros(7))
    with pytest.raises(ValueError, match="joints demo needs"):
        next(d for d in D.make_demos(("joints",), quick=True)).summarise({}, DT)


@pytest.mark.parametrize("overrides, applies", [
    ({}, True),                                                    # config1, config2, config3
    ({"rsi": False}, True),                                        # norsi (the flat layout's name)
    ({"reset.rsi": False}, True),                                  # norsi
    ({"imitation_decay_alpha": 0.25}, False),
    ({"reward": {"imitation_decay_alpha": 0.5}}, False),
    ({"imitation_reward": False}, False),                          # PPO baseline
    ({"imitation_reward": False, "reference_in_observation": False}, False),   # noref
])
def test_walk_criterion_applies_to_the_full_imitation_reward(overrides, applies):
    good = {"ref_hip_rmse_deg_1.2mps": 1.0, "ref_knee_rmse_deg_1.2mps": 1.5, "ref_ankle_rmse_deg_1.2mps": 9.0,
            "torso_pitch_mean_abs_deg_1.2mps": 1.0, "torso_pitch_peak_abs_deg_1.2mps": 3.0}
    bad = {**good, "ref_knee_rmse_deg_1.2mps": 22.0, "torso_pitch_mean_abs_deg_1.2mps": 10.0}
    task = {"walk_task_pass": True, "walk_pass": True}
    assert D.walk_verdict(task, good, overrides)["walk_pass"] is True
    v = D.walk_verdict(task, bad, overrides)
    assert v["walk_imitation_applies"] is applies and v["walk_imitation_pass"] is False
    assert v["walk_imitation_failed"] == "knee,torso_pitch_mean_abs"
    assert v["walk_pass"] is (not applies)
    assert D.walk_verdict({"walk_task_pass": False, "walk_pass": False}, good, overrides)["walk_pass"] is False
    # no joints results: the criterion cannot be met where it applies
    assert D.walk_verdict(task, None, overrides)["walk_pass"] is (not applies)


def test_limits_are_the_issue_s_and_at_1p2_mps():
    assert imitation.CRITERION == {"hip": 3.0, "knee": 5.0, "ankle": 10.0, "torso_pitch_mean_abs": 5.0}
    assert imitation.HEADLINE_SPEED_MPS == 1.2 and imitation.SPEEDS_MPS == (0.6, 1.2, 1.8)
    at = lambda k, v: {f"ref_{k}_rmse_deg_1.2mps": v}
    base = {**at("hip", 3.0), **at("knee", 5.0), **at("ankle", 10.0), "torso_pitch_mean_abs_deg_1.2mps": 5.0}
    assert imitation.verdict(base)["imitation_pass"] is True                   # limits are inclusive
    assert imitation.verdict({**base, **at("ankle", 10.01)})["imitation_failed"] == ["ankle"]
    assert imitation.verdict({**base, **at("hip", math.nan)})["imitation_failed"] == ["hip"]


def test_walk_demo_brings_the_joints_demo():
    assert [d.name for d in D.make_demos(("walk",))] == ["walk", "joints"]
