"""C3D reader and corpus builder (issue 2, data point 1).

(a) A walking trial written here with ezc3d from a planar leg model with known, band-limited joint angles,
    read back through the reader: angles, events, periods, speed and leg lengths recovered.
(b) The real Vicon file in tests/data/ (a countermovement jump, MIT, see tests/data/README.md): low-level
    access works, the gait reader refuses it with a clear "missing gait markers / events" error.
"""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
import sys
from pathlib import Path

import ezc3d
import numpy as np
import pytest

from mjx_biped.gait import segmentation as gseg
from mjx_biped.gait.c3d import C3DGaitError, read_c3d
from mjx_biped.gait.segmentation import GaitConfig, read_gait_trial
from mjx_biped.gait.conventions import GAIT_JOINTS
from mjx_biped.gait.cycles import N_SAMPLES, GaitCorpus

DATA = Path(__file__).parent / "data"
VICON = DATA / "vicon_CMJ_kinem_kinet_emg.c3d"
RATE = 100.0
THIGH, SHANK = 0.43, 0.42


# --------------------------------------------------------------------------------------------------
# A synthetic walking trial
# --------------------------------------------------------------------------------------------------
def true_angles(phase_rad):
    """One leg's robot-convention angles (hip, knee, ankle) in rad at stride phase (0 = right foot strike)
    -- low-order harmonics (<= 2 per stride), so the 5 Hz filter and the 10 Hz samples keep them."""
    ph = np.asarray(phase_rad)
    hip = 0.12 + 0.33 * np.cos(ph) + 0.04 * np.sin(2 * ph)
    knee = -(0.55 - 0.22 * np.cos(ph - 0.9) - 0.12 * np.cos(2 * ph - 2.2))
    ankle = 0.03 + 0.10 * np.sin(ph + 0.4) + 0.04 * np.cos(2 * ph - 0.5)
    return np.stack([hip, knee, ankle], axis=-1)


def truth_q(t, t_strike, period):
    phi = 2 * np.pi * (np.asarray(t) - t_strike) / period
    return np.concatenate([true_angles(phi), true_angles(phi + np.pi)], axis=-1)


def write_walking_c3d(path, *, progression=(-1.0, 0.0, 0.0), vertical=(0.0, 0.0, 1.0), speed=1.25,
                      period=1.1, n_cycles=3, first_frame=57, units="mm", legs_m=(0.912, 0.905),
                      leg_unit="m", leg_layout="labels", gaps=(), zero_gaps=(), events=True, extra_strike=None,
                      relative_events=False, heel_raise=0.0, static_angles=None):
    """Write a planar walking trial in the Schreiber layout; return the ground truth."""
    p, u = np.asarray(progression, float), np.asarray(vertical, float)
    n = np.cross(p, u)  # right lateral
    t_lead, t_tail = 0.35, 0.45
    n_frames = int(round((t_lead + n_cycles * period + t_tail) * RATE))
    t = (first_frame + np.arange(n_frames)) / RATE
    t_strike0 = t[0] + t_lead
    phi = 2 * np.pi * (t - t_strike0) / period
    origin = np.array([2.0, -0.4, 0.05])
    centre = (origin + np.outer(speed * (t - t[0]) + 0.008 * np.sin(2 * phi), p)
              + np.outer(0.93 + 0.015 * np.cos(2 * phi), u))
    q = truth_q(t, t_strike0, period)
    if static_angles is not None:  # a standing trial: no motion, these (hip, knee, ankle) on both legs
        q = np.tile(np.asarray(static_angles, float), (n_frames, 2))
        centre = origin + np.outer(np.full(n_frames, 0.93), u)
    markers = {"SJN": centre + 0.5 * u + 0.03 * p, "SXS": centre + 0.35 * u + 0.05 * p}

    def plane(a, b):  # sagittal coordinates -> lab
        return np.outer(a, p) + np.outer(b, u)

    for side, lat, qs in (("R", 1.0, q[:, 0:3]), ("L", -1.0, q[:, 3:6])):
        th = qs[:, 0]
        sh = th + qs[:, 1]
        ft = sh + qs[:, 2]
        ftc = centre + lat * 0.11 * n
        fle = ftc + plane(THIGH * np.sin(th), -THIGH * np.cos(th)) + lat * 0.01 * n
        fal = fle + plane(SHANK * np.sin(sh), -SHANK * np.cos(sh))
        d, nf = plane(np.cos(ft), np.sin(ft)), plane(-np.sin(ft), np.cos(ft))
        markers.update({f"{side}_FTC": ftc, f"{side}_FLE": fle, f"{side}_FAL": fal,
                        # heel_raise > 0 puts the calcaneus marker higher than the M1 marker, as on
                        # a real foot: the FCC -> FM1 line then points down by atan(heel_raise / 0.2)
                        f"{side}_FCC": fal - 0.06 * d - (0.035 - heel_raise) * nf,
                        f"{side}_FM1": fal + 0.14 * d - 0.035 * nf + lat * 0.01 * n})
    scale = {"mm": 1000.0, "m": 1.0}[units]
    labels = list(markers)
    pts = np.ones((4, len(labels), n_frames))
    for i, name in enumerate(labels):
        pts[:3, i, :] = markers[name].T * scale
    for name, a, b in gaps:
        pts[:3, labels.index(name), a:b] = np.nan
    for name, a, b in zero_gaps:
        pts[:3, labels.index(name), a:b] = 0.0

    c = ezc3d.c3d()
    c["parameters"]["POINT"]["RATE"]["value"] = [RATE]
    c["parameters"]["POINT"]["LABELS"]["value"] = labels
    c["parameters"]["POINT"]["UNITS"]["value"] = [units]
    c["data"]["points"] = pts
    c["header"]["points"]["first_frame"] = first_frame
    strikes_r = t_strike0 + period * np.arange(n_cycles + 1)
    if extra_strike is not None:
        strikes_r = np.sort(np.append(strikes_r, extra_strike))
    if events:
        ev = ([("Foot Strike", "Right", x) for x in strikes_r]
              + [("Foot Strike", "Left", x) for x in t_strike0 + period * (np.arange(n_cycles) + 0.5)]
              + [("Foot Off", "Right", x) for x in t_strike0 + period * (np.arange(n_cycles) + 0.62)]
              + [("Foot Off", "Left", x) for x in t_strike0 + period * (np.arange(n_cycles) + 0.12)])
        c.add_parameter("EVENT", "USED", [len(ev)])
        c.add_parameter("EVENT", "LABELS", [e[0] for e in ev])
        c.add_parameter("EVENT", "CONTEXTS", [e[1] for e in ev])
        shift = t[0] if relative_events else 0.0  # some exporters count from the first stored frame
        c.add_parameter("EVENT", "TIMES", np.array([[0.0] * len(ev), [e[2] - shift for e in ev]]))
    legs = [x * 1000.0 if leg_unit == "mm" else x for x in legs_m]
    if leg_layout == "labels":
        c.add_parameter("SUBJECT", "USED", [6])
        c.add_parameter("SUBJECT", "LABELS", ["age", "gender", "weight", "height", "R_legLength", "L_legLength"])
        c.add_parameter("SUBJECT", "UNITS", ["years", "adimensioned", "kg", "m", leg_unit, leg_unit])
        c.add_parameter("SUBJECT", "VALUES", [31.0, 1.0, 72.0, 1.76] + legs)
    elif leg_layout == "params":
        c.add_parameter("SUBJECT", "R_LEGLENGTH", [legs[0]])
        c.add_parameter("SUBJECT", "L_LEGLENGTH", [legs[1]])
    c.write(str(path))
    return dict(t_strike0=t_strike0, period=period, strikes=strikes_r, speed=speed, legs=np.asarray(legs_m),
                n_frames=n_frames, first_frame=first_frame)


@pytest.fixture(scope="module")
def walking(tmp_path_factory):
    path = tmp_path_factory.mktemp("c3d") / "S01_C3_01.c3d"
    return path, write_walking_c3d(path)


def _check_cycles(tc, truth, expect_starts):
    np.testing.assert_allclose(tc.start_s, expect_starts, atol=1e-5)
    np.testing.assert_allclose(tc.period_s, truth["period"], atol=1e-5)
    np.testing.assert_allclose(tc.speed_mps, truth["speed"], rtol=5e-3)
    np.testing.assert_allclose(tc.leg_length_m, truth["legs"], atol=1e-5)
    phase = np.arange(N_SAMPLES) / N_SAMPLES
    for k, ts in enumerate(tc.start_s):
        want = truth_q(ts + phase * truth["period"], truth["t_strike0"], truth["period"])
        err = np.rad2deg(np.abs(tc.cycles_rad[k] - want)).max(axis=0)
        assert np.all(err < 0.5), f"cycle {k}: max error per joint {dict(zip(GAIT_JOINTS, err.round(3)))} deg"


# --------------------------------------------------------------------------------------------------
# (a) synthetic walking trial
# --------------------------------------------------------------------------------------------------
def test_low_level_access_of_written_file(walking):
    path, truth = walking
    tr = read_c3d(path)
    assert tr.rate_hz == RATE and tr.n_frames == truth["n_frames"] and tr.first_frame == truth["first_frame"]
    assert tr.units == "mm" and "R_FTC" in tr.labels
    np.testing.assert_allclose(tr.event_times("Foot Strike", "Right"), truth["strikes"], atol=1e-5)
    assert tr.time_s[0] == pytest.approx(truth["first_frame"] / RATE)


def test_walking_trial_recovered(walking):
    path, truth = walking
    tc = read_gait_trial(path)
    assert len(tc) == 3 and tc.rejected == ()
    assert tc.subject == path.parent.name and tc.trial == "S01_C3_01"
    assert tc.info["trunk_marker"] == "SJN" and tc.info["vertical"] == [0.0, 0.0, 1.0]
    assert tc.info["event_time_shift_s"] == 0.0 and tc.info["heel_ahead_at_strike_m"] > 0.05
    np.testing.assert_allclose(tc.info["progression"], [-1.0, 0.0, 0.0], atol=1e-3)
    _check_cycles(tc, truth, truth["strikes"][:-1])


@pytest.mark.parametrize("kw", [
    dict(progression=(0.0, 1.0, 0.0), units="m", leg_unit="mm", period=1.25, speed=0.9),
    dict(progression=(1.0, 0.0, 0.0), vertical=(0.0, 1.0, 0.0), leg_layout="params", leg_unit="mm",
         first_frame=0, period=0.98, speed=1.6),
])
def test_other_lab_frames_units_and_layouts(tmp_path, kw):
    path = tmp_path / "S02_C4_03.c3d"
    truth = write_walking_c3d(path, **kw)
    tc = read_gait_trial(path, GaitConfig(cutoff_hz=4.0))
    assert len(tc) == 3
    _check_cycles(tc, truth, truth["strikes"][:-1])
    assert "mm" in tc.info["leg_lengths"]


@pytest.mark.parametrize("first_frame", [57, 400])
def test_events_relative_to_first_frame(tmp_path, first_frame):
    """Event times counted from the first stored frame instead of the C3D clock are put back on it (both
    when the shifted strikes still fall inside the recording, 57, and when they do not, 400)."""
    path = tmp_path / "S03_C4_01.c3d"
    truth = write_walking_c3d(path, first_frame=first_frame, relative_events=True)
    tc = read_gait_trial(path)
    assert tc.info["event_time_shift_s"] == pytest.approx(first_frame / RATE)
    assert len(tc) == 3 and tc.info["heel_ahead_at_strike_m"] > 0.05
    _check_cycles(tc, truth, truth["strikes"][:-1])


def test_gaps_filled_or_cycle_rejected(tmp_path):
    path = tmp_path / "S01_C2_01.c3d"
    # frames: strikes at 35, 145, 255, 365 -> a 6-frame gap in cycle 0 is filled, a 0.4 s gap (and a
    # zero-coded gap) late in cycle 2 reject that cycle only
    truth = write_walking_c3d(path, gaps=[("R_FLE", 80, 86), ("L_FAL", 300, 340)], zero_gaps=[("R_FM1", 60, 64)])
    tc = read_gait_trial(path)
    assert len(tc) == 2 and len(tc.rejected) == 1
    assert "L_FAL" in tc.rejected[0] and "cycle 2" in tc.rejected[0]
    _check_cycles(tc, truth, truth["strikes"][:2])


def test_missing_right_strike_detected(tmp_path):
    path = tmp_path / "S01_C1_02.c3d"
    truth = write_walking_c3d(path)
    tr = read_c3d(path)
    keep = [e for e in tr.events if not (e.context == "Right" and e.label == "Foot Strike"
                                         and abs(e.time_s - truth["strikes"][1]) < 1e-3)]
    tc = gseg.gait_cycles(dataclasses.replace(tr, events=tuple(keep)))
    # the 2-period "cycle" holds two left strikes -> rejected; the last cycle stays
    assert len(tc) == 1 and "left foot strikes" in tc.rejected[0]
    np.testing.assert_allclose(tc.start_s, truth["strikes"][2:3], atol=1e-5)


def test_sign_conventions_by_hand():
    """Thigh forward -> hip > 0; knee bent -> knee < 0; toes up -> ankle > 0 (robot convention)."""
    p, u = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    m = {}
    for s in ("R", "L"):
        m[f"{s}_FTC"] = np.array([0.0, 0, 0.9])
        m[f"{s}_FLE"] = m[f"{s}_FTC"] + 0.4 * np.array([np.sin(0.3), 0, -np.cos(0.3)])      # thigh +0.3
        m[f"{s}_FAL"] = m[f"{s}_FLE"] + 0.4 * np.array([np.sin(-0.2), 0, -np.cos(-0.2)])    # shank -0.2
        m[f"{s}_FCC"] = m[f"{s}_FAL"] + np.array([-0.05, 0, -0.03])
        m[f"{s}_FM1"] = m[f"{s}_FCC"] + 0.2 * np.array([np.cos(-0.2 + 0.1), 0, np.sin(-0.2 + 0.1)])  # +0.1
    q = gseg.sagittal_angles(m, p, u)
    np.testing.assert_allclose(q, [0.3, -0.5, 0.1, 0.3, -0.5, 0.1], atol=1e-12)
    # viewed walking the other way (progression -x, mirrored markers) the angles are the same
    mirror = {k: v * np.array([-1, 1, 1]) for k, v in m.items()}
    np.testing.assert_allclose(gseg.sagittal_angles(mirror, -p, u), q, atol=1e-12)


def test_static_ankle_offset(tmp_path):
    """Markers whose heel -> toe line tilts 5.7 deg down: the geometric zero reads the ankle 5.7 deg too
    plantarflexed; the offset from a static trial (standing with the feet at right angles) removes it."""
    raise_m, tilt = 0.02, np.arctan2(0.02, 0.20)
    static = tmp_path / "S01_ST.c3d"
    write_walking_c3d(static, static_angles=(0.0, 0.0, 0.0), events=False, heel_raise=raise_m)
    off = gseg.static_ankle_offset(static)
    np.testing.assert_allclose(off, [-tilt, -tilt], atol=1e-4)
    walk = tmp_path / "S01_C3_01.c3d"
    truth = write_walking_c3d(walk, heel_raise=raise_m)
    plain = read_gait_trial(walk)
    np.testing.assert_allclose(plain.cycles_rad[..., [2, 5]] - truth_q(
        plain.start_s[:, None] + np.arange(N_SAMPLES) / N_SAMPLES * truth["period"], truth["t_strike0"],
        truth["period"])[..., [2, 5]], -tilt, atol=np.deg2rad(0.5))
    _check_cycles(read_gait_trial(walk, ankle_offset_rad=off), truth, truth["strikes"][:-1])


@pytest.mark.parametrize("case, needle", [
    ("events", "missing gait events"),
    ("legs", "missing SUBJECT leg lengths"),
    ("leg_unit", "implausible R_legLength"),
    ("marker", "missing gait markers: L_FCC"),
    ("text", "not a C3D file"),
    ("truncated", "truncated C3D file"),
])
def test_errors_name_file_and_problem(tmp_path, case, needle):
    path = tmp_path / f"bad_{case}.c3d"
    if case == "text":
        path.write_text("frame,x,y,z\n" * 100)
    elif case == "truncated":
        write_walking_c3d(path)
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif case == "marker":
        write_walking_c3d(path)
        c = ezc3d.c3d(str(path))
        labels = c["parameters"]["POINT"]["LABELS"]["value"]
        c["parameters"]["POINT"]["LABELS"]["value"] = ["XX" if x == "L_FCC" else x for x in labels]
        c.write(str(path))
    else:
        write_walking_c3d(path, events=case != "events", leg_layout="none" if case == "legs" else "labels",
                          legs_m=(91.2, 90.5) if case == "leg_unit" else (0.912, 0.905))
    with pytest.raises(C3DGaitError) as ei:
        read_gait_trial(path)
    msg = str(ei.value)
    assert str(path) in msg and needle in msg, msg


# --------------------------------------------------------------------------------------------------
# corpus CLI
# --------------------------------------------------------------------------------------------------
def _dataset(root: Path, walking_path: Path):
    (root / "S01").mkdir(parents=True)
    (root / "S02").mkdir()
    shutil.copy(walking_path, root / "S01" / "S01_C3_01.c3d")
    shutil.copy(walking_path, root / "S01" / "S01_ST.c3d")  # static trial: not a walking trial
    data = walking_path.read_bytes()
    (root / "S01" / "S01_C3_02.c3d").write_bytes(data[: len(data) // 3])  # truncated
    (root / "S02" / "S02_C1_01.c3d").write_text("not a c3d file\n")


def test_corpus_cli_reports_and_skips_bad_trials(tmp_path, walking, capsys):
    from mjx_biped.gait import corpus

    _dataset(tmp_path / "ds", walking[0])
    out = tmp_path / "corpus.npz"
    rc = corpus.main(["--schreiber", str(tmp_path / "ds"), "--out", str(out), "--cutoff-hz", "4"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "S01_C3_02.c3d" in text and "truncated" in text and "S02_C1_01.c3d" in text and "not a C3D" in text
    assert "trials read: 1" in text and "skipped: 2" in text and "cycles: 3" in text
    assert "static trials ignored: 1" in text
    gc = GaitCorpus.load(out)
    assert len(gc) == 3 and gc.subjects == ["S01"] and set(gc.trial.tolist()) == {"S01_C3_01"}
    md = gc.metadata
    assert md["synthetic"] is False and md["cutoff_hz"] == 4.0 and md["rate_hz"] == 10.0
    assert md["trial_errors"] == 2 and "CC BY 4.0" in md["licence"] and "Schreiber" in md["citation"]
    assert {e["file"].rsplit("/", 1)[-1] for e in md["skipped_trials"]} == {"S01_C3_02.c3d", "S02_C1_01.c3d"}


def test_corpus_cli_fails_when_nothing_read(tmp_path):
    ds = tmp_path / "ds"
    (ds / "S09").mkdir(parents=True)
    (ds / "S09" / "S09_C2_01.c3d").write_text("junk")
    r = subprocess.run([sys.executable, "-m", "mjx_biped.gait.corpus", "--schreiber", str(ds),
                        "--out", str(tmp_path / "c.npz")], capture_output=True, text=True, timeout=120,
                       cwd=Path(__file__).resolve().parents[1])
    assert r.returncode != 0
    assert "S09_C2_01.c3d" in r.stdout + r.stderr and not (tmp_path / "c.npz").exists()


def test_corpus_cli_reads_only_the_datasets_layout(tmp_path, walking, capsys):
    """A directory without the layout <subject>/<subject>_C<k>_<nn>.c3d (e.g. test leftovers) is refused;
    in a dataset, files outside the layout are listed with the reason and not read."""
    from mjx_biped.gait import corpus
    junk = tmp_path / "junk"
    (junk / "a" / "b").mkdir(parents=True)
    shutil.copy(walking[0], junk / "walk.c3d")                      # no subject folder
    shutil.copy(walking[0], junk / "a" / "b" / "S01_C1_01.c3d")     # too deep
    assert corpus.main(["--schreiber", str(junk), "--out", str(tmp_path / "j.npz")]) == 2
    err = capsys.readouterr().err
    assert "no walking trial in the dataset's layout <subject>/<subject>_C<k>_<nn>.c3d" in err
    assert "walk.c3d" in err and "not in a subject folder" in err and not (tmp_path / "j.npz").exists()
    ds = tmp_path / "ds"
    _dataset(ds, walking[0])
    shutil.copy(walking[0], ds / "S02" / "S01_C3_01.c3d")            # another subject's file in S02/
    by_subject, _, others, _ = corpus.find_trials(ds)
    assert {k: [f.name for f in v] for k, v in by_subject.items()} == {
        "S01": ["S01_C3_01.c3d", "S01_C3_02.c3d"], "S02": ["S02_C1_01.c3d"]}
    assert [(f.name, why) for f, why in others] == [
        ("S01_C3_01.c3d", "subject prefix 'S01' differs from its folder 'S02'")]


# --------------------------------------------------------------------------------------------------
# (b) the real Vicon file (a jump)
# --------------------------------------------------------------------------------------------------
def test_vicon_file_low_level_access():
    tr = read_c3d(VICON)
    assert tr.n_points == 42 and tr.rate_hz == 200.0 and tr.n_frames == 1600
    assert tr.labels[0] == "Right_Hombro" and "*18" in tr.labels and "USERMO9" in tr.labels
    assert tr.units == "mm" and tr.events == ()
    assert tr.param("SUBJECTS", "NAMES") == ["S03"]
    rh = tr.marker("Right_Hombro")
    assert rh.shape == (1600, 3) and np.nanmax(np.abs(rh)) < 5.0  # metres


def test_vicon_jump_rejected_with_clear_error():
    with pytest.raises(C3DGaitError) as ei:
        read_gait_trial(VICON)
    msg = str(ei.value)
    assert "vicon_CMJ_kinem_kinet_emg.c3d" in msg
    assert "missing gait markers" in msg and "R_FTC" in msg and "missing gait events" in msg
    assert "missing SUBJECT leg lengths" in msg
