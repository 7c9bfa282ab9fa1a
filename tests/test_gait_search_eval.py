"""The generator grid-search CLI (``mjx_biped.gait.search``) and evaluation CLI (``mjx_biped.gait.evaluate``)."""

from __future__ import annotations

import csv
import json

import jax.numpy as jnp
import numpy as np
import pytest

from mjx_biped.gait import evaluate as ev
from mjx_biped.gait import normative as nm
from mjx_biped.gait import reference, search
from mjx_biped.gait.cycles import N_JOINTS, N_SAMPLES, GaitCorpus
from mjx_biped.gait.generator import GeneratorConfig, train_models

CLASSES = nm.SPEED_CLASSES


def tiny_corpus(n_subjects=10, cycles_per_subject=8, seed=0) -> GaitCorpus:
    """Cycles whose amplitude and period depend smoothly on speed, plus a per-subject offset."""
    rng = np.random.default_rng(seed)
    phase = np.arange(N_SAMPLES) / N_SAMPLES
    cycles, speed, legs, subject, trial = [], [], [], [], []
    for s in range(n_subjects):
        leg = rng.uniform(0.8, 1.0)
        offset = rng.normal(0, 0.02, size=N_JOINTS)
        for c in range(cycles_per_subject):
            v = rng.uniform(0.5, 1.8)
            q = np.stack([(0.2 + 0.1 * v) * np.sin(2 * np.pi * (phase + j / 6)) for j in range(N_JOINTS)], axis=-1)
            cycles.append(q + offset)
            speed.append(v)
            legs.append((leg, leg - 0.01))
            subject.append(f"S{s:02d}")
            trial.append(f"{CLASSES[c % len(CLASSES)]}_{c:02d}")
    speed = np.array(speed)
    return GaitCorpus(cycles_rad=np.array(cycles, np.float32), period_s=(1.4 - 0.3 * speed).astype(np.float32),
                      speed_mps=speed.astype(np.float32), leg_length_m=np.array(legs, np.float32),
                      subject=np.array(subject), trial=np.array(trial),
                      metadata={"source": "test: analytic cycles", "synthetic": True})


# ----------------------------------------------------------------------------------------------------------
# search
# ----------------------------------------------------------------------------------------------------------

QUICK_ARGS = ["--quick", "--max-epochs", "20", "--epochs-per-call", "10", "--layers", "1,2", "--widths", "8",
              "--batches", "16"]


def _csv_rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _ranked_table(md_path):
    """(rank, layers, width, lr, val loss mean) of the Markdown table rows."""
    rows = []
    for line in md_path.read_text().splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 12 and cells[0].isdigit():
            rows.append((int(cells[0]), int(cells[1]), int(cells[2]), float(cells[5]),
                         float(cells[7].split("±")[0])))
    return rows


def test_quick_search_end_to_end_and_resume(tmp_path, monkeypatch):
    corpus_path = tiny_corpus().save(tmp_path / "corpus.npz")
    out = tmp_path / "search"
    args = ["--out", str(out), "--corpus", str(corpus_path)] + QUICK_ARGS
    search.main(args)

    rows = _csv_rows(out / "results.csv")
    # quick grid, shrunk further: layers {1, 2} x width {8} x batch {16} x relu = 2 groups, 2 lrs x 2 seeds each
    assert len(rows) == 2 * 1 * 2 * 2
    assert {(r["hidden_layers"], r["width"]) for r in rows} == {("1", "8"), ("2", "8")}
    assert {(float(r["learning_rate"]), int(r["seed"])) for r in rows} == {(1e-3, 0), (1e-3, 1), (1e-4, 0), (1e-4, 1)}
    for r in rows:
        assert 0 <= int(r["best_epoch"]) < int(r["epochs_run"]) <= 20
        assert float(r["val_loss"]) > 0 and float(r["val_rmse_deg"]) > 0 and float(r["test_rmse_deg"]) > 0
    for name in ("results.md", "run.json", "search.json"):
        assert (out / name).is_file()
    assert json.loads((out / "run.json").read_text())["seed"] == 0

    # ranking: one table row per configuration, ordered by the mean over seeds of val loss from the CSV
    table = _ranked_table(out / "results.md")
    assert [t[0] for t in table] == list(range(1, 5))
    means = {}
    for r in rows:
        means.setdefault((int(r["hidden_layers"]), int(r["width"]), float(r["learning_rate"])), []).append(
            float(r["val_loss"]))
    for _, layers, width, lr, shown in table:
        assert shown == pytest.approx(np.mean(means[(layers, width, lr)]), abs=6e-5)
    shown = [t[4] for t in table]
    assert shown == sorted(shown)

    # resume: nothing left to train
    calls = []
    real_train_group = search.train_group
    monkeypatch.setattr(search, "train_group", lambda shape, *a, **k: calls.append(shape) or real_train_group(
        shape, *a, **k))
    search.main(args)
    assert calls == []
    assert _csv_rows(out / "results.csv") == rows

    # drop one group's rows (and leave a partial one): only that group is trained again
    kept = [r for r in rows if not (r["hidden_layers"] == "2" and r["width"] == "8")]
    partial = [r for r in rows if r["hidden_layers"] == "2" and r["width"] == "8"][:1]
    with open(out / "results.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=search.COLUMNS)
        w.writeheader()
        w.writerows(kept + partial)
    search.main(args)
    assert [(c["hidden_layers"], c["width"]) for c in calls] == [(2, 8)]
    again = _csv_rows(out / "results.csv")
    assert len(again) == 8
    assert again[: len(kept)] == kept  # groups already done are untouched

    # a different training setting in the same directory is refused
    with pytest.raises(ValueError, match="other settings"):
        search.main(["--out", str(out), "--corpus", str(corpus_path), "--quick", "--max-epochs", "30",
                     "--layers", "1,2", "--widths", "8", "--batches", "16"])


def test_rank_configurations_order():
    base = dict(hidden_layers=1, width=8, activation="relu", batch_size=16, best_epoch=1, epochs_run=2,
                test_rmse_deg=1.0, test_period_rmse_pct=1.0, group_wall_s=1.0, n_models_in_group=2)
    rows = [dict(base, learning_rate=1e-3, seed=0, val_loss=0.5, val_rmse_deg=2.0),
            dict(base, learning_rate=1e-3, seed=1, val_loss=0.3, val_rmse_deg=4.0),   # mean 0.4, rmse 3
            dict(base, learning_rate=1e-4, seed=0, val_loss=0.2, val_rmse_deg=5.0),
            dict(base, learning_rate=1e-4, seed=1, val_loss=0.4, val_rmse_deg=5.0)]   # mean 0.3, rmse 5
    by_loss = search.rank_configurations(rows, "val_loss")
    assert [e["learning_rate"] for e in by_loss] == [1e-4, 1e-3]
    assert by_loss[0]["val_loss_mean"] == pytest.approx(0.3)
    assert by_loss[0]["val_loss_sd"] == pytest.approx(np.std([0.2, 0.4], ddof=1))
    assert [e["learning_rate"] for e in search.rank_configurations(rows, "val_rmse_deg")] == [1e-3, 1e-4]


# ----------------------------------------------------------------------------------------------------------
# evaluate
# ----------------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tiny_generator():
    corpus = tiny_corpus()
    train, val = corpus.select(~np.isin(corpus.subject, ["S00", "S01"])), corpus.select(corpus.subject == "S00")
    config = GeneratorConfig(hidden_layers=1, width=8, batch_size=16, max_epochs=10, epochs_per_call=10,
                             learning_rate=1e-3)
    result = train_models(config, train, val, [1e-3], [0], progress=False)
    return reference.Generator(jnp_tree(result.params[0]), result.stats, config,
                               {"test_subjects": ["S01", "S99"], "corpus_sha256": "x"})


def jnp_tree(tree):
    import jax
    return jax.tree.map(jnp.asarray, tree)


def corpus_from_generator(gen, subjects=("S01", "S02", "S03"), per_class=2, leg=(0.9, 0.88)):
    """A corpus whose cycles and periods are the generator's own output at each cycle's speed and legs."""
    speed, subject, trial = [], [], []
    for s in subjects:
        for k, name in enumerate(CLASSES):
            for c in range(per_class):
                speed.append(0.5 + 0.3 * k + 0.05 * c)
                subject.append(s)
                trial.append(f"{name}_{c:02d}")
    speed = np.array(speed, np.float32)
    legs = np.tile(np.array(leg, np.float32), (len(speed), 1))
    cyc, period = ev.predict(gen, speed, legs)
    return GaitCorpus(cycles_rad=cyc.astype(np.float32), period_s=period.astype(np.float32), speed_mps=speed,
                      leg_length_m=legs, subject=np.array(subject), trial=np.array(trial),
                      metadata={"source": "test: generator output", "synthetic": True})


def normative_from_generator(gen, hip_offset_deg=1.0, leg_length_m=0.9):
    """A NormativeGait whose mean right-leg curve is the generator's at L = 0.9 m, hip shifted by a constant."""
    speed_star = np.array([0.2, 0.3, 0.4, 0.5, 0.6])
    cyc, _ = ev.predict(gen, nm.froude_speed_mps(speed_star, leg_length_m), np.full((5, 2), leg_length_m))
    mean = cyc[..., :3].copy()
    mean[..., 0] += np.deg2rad(hip_offset_deg)
    k = np.ones(5)
    return nm.NormativeGait(classes=CLASSES, speed_star_mean=speed_star, speed_star_sd=0.05 * k,
                            cadence_star_mean=np.array([0.5, 0.6, 0.7, 0.8, 0.9]), cadence_star_sd=0.05 * k,
                            foot_off_pct_mean=60 * k, foot_off_pct_sd=2 * k, n_trials=10 * k, mean_rad=mean,
                            sd_rad=np.full_like(mean, 0.1), metadata={"source": "test"}), cyc


def test_metric_functions_hand_cases():
    base = np.zeros((4, N_SAMPLES, N_JOINTS))
    a = np.deg2rad(3.0)
    cycles = base + np.array([a, -a, a, -a])[:, None, None]     # pointwise SD (ddof 0) = a everywhere
    np.testing.assert_allclose(ev.between_cycle_sd_deg(cycles), 3.0)
    # subjects' means +a and -a: SD (ddof 1) of {a, -a} = a sqrt(2)
    assert np.all(np.isnan(ev.between_subject_sd_deg(cycles, ["x"] * 4)))   # one subject: undefined
    np.testing.assert_allclose(ev.between_subject_sd_deg(cycles, ["x", "y", "x", "y"]), 3.0 * np.sqrt(2))
    np.testing.assert_allclose(ev.rmse_per_joint_deg(base + a, base), 3.0)
    pred = base.copy()
    pred[..., 2] += np.deg2rad(4.0) * np.sin(2 * np.pi * np.arange(N_SAMPLES) / N_SAMPLES)[None, :]
    np.testing.assert_allclose(ev.rmse_per_joint_deg(pred, base), [0, 0, 4 / np.sqrt(2), 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(ev.cadence_steps_per_min([1.0, 1.2]), [120.0, 100.0])


def test_speed_classes_from_labels_or_binned(tiny_generator):
    norm, _ = normative_from_generator(tiny_generator)
    corpus = tiny_corpus()
    labels, how = ev.assign_speed_classes(corpus, norm)
    assert "own class label" in how and list(labels[:5]) == list(CLASSES)
    unlabelled = GaitCorpus(**{**{f: getattr(corpus, f) for f in ("cycles_rad", "period_s", "leg_length_m",
                                                                    "subject", "metadata")},
                               "trial": np.array([f"t{i}" for i in range(len(corpus))]),
                               "speed_mps": nm.froude_speed_mps(np.resize([0.21, 0.34, 0.36, 0.7, 0.1], len(corpus)),
                                                                corpus.leg_length_m.mean(axis=1)).astype(np.float32)})
    labels, how = ev.assign_speed_classes(unlabelled, norm)
    assert "binned" in how
    # class means 0.2..0.6, edges 0.25, 0.35, 0.45, 0.55
    assert list(labels[:5]) == ["VerySlow", "Slow", "Free", "VeryFast", "VerySlow"]


def test_evaluate_generator_against_its_own_output(tiny_generator):
    gen = tiny_generator
    corpus = corpus_from_generator(gen)
    norm, gen_at_norm = normative_from_generator(gen, hip_offset_deg=1.0)
    r = ev.evaluate_generator(gen, corpus, norm)
    assert r["test_subjects"] == ["S01"] and "1 of 2" in r["test_subjects_how"]
    for row in r["held_out"]:
        assert row["n_test_cycles"] == 2
        np.testing.assert_allclose(row["rmse_deg"], 0.0, atol=1e-3)     # the corpus is the generator's output
        assert all(row["passed"])                                        # 0 < SD over speeds within the class
    for c in r["cadence"]:
        assert c["error_steps_per_min_rms"] == pytest.approx(0.0, abs=1e-3)
        assert c["generated_steps_per_min_mean"] == pytest.approx(c["data_steps_per_min_mean"], rel=1e-5)
    # (c): the right hip is offset by exactly 1 deg, right knee and ankle are the generator's own; the left leg
    # is compared with the right-leg curve shifted by half a cycle (computed here independently)
    for i, row in enumerate(r["normative"]["per_class"]):
        np.testing.assert_allclose(row["rmse_deg"][:3], [1.0, 0.0, 0.0], atol=2e-3)
        right = gen_at_norm[i, :, :3] + np.array([np.deg2rad(1.0), 0, 0])
        left_expected = np.rad2deg(np.sqrt(np.mean((gen_at_norm[i, :, 3:] - np.roll(right, 16, axis=0)) ** 2,
                                                   axis=0)))
        np.testing.assert_allclose(row["rmse_deg"][3:], left_expected, rtol=1e-4, atol=1e-4)
        assert row["normative_steps_per_min_mean"] == pytest.approx(
            norm.cadence_star_mean[i] * np.sqrt(9.81 / 0.9) * 60)
        assert row["speed_mps"] == pytest.approx(norm.speed_star_mean[i] * np.sqrt(9.81 * 0.9), rel=1e-6)
    assert r["targets"]["normative_mean_within_2_deg"]["passed"] == bool(max(
        max(row["rmse_deg"]) for row in r["normative"]["per_class"]) <= 2.0)
    assert r["targets"]["held_out_rmse_below_between_cycle_sd"]["passed"]


def test_evaluate_cli_writes_files_and_falls_back_to_all_subjects(tiny_generator, tmp_path, capsys):
    gen = reference.Generator(tiny_generator.params, tiny_generator.stats, tiny_generator.config,
                              {"test_subjects": ["nobody"]})
    gen_path = gen.save(tmp_path / "gen.msgpack")
    corpus = corpus_from_generator(gen)
    bumped = GaitCorpus(**{**{f: getattr(corpus, f) for f in ("period_s", "speed_mps", "leg_length_m", "subject",
                                                              "trial", "metadata")},
                           "cycles_rad": corpus.cycles_rad + np.float32(np.deg2rad(5.0))})
    corpus_path = bumped.save(tmp_path / "corpus.npz")
    norm_path = normative_from_generator(gen)[0].save(tmp_path / "norm.npz")
    out = tmp_path / "eval"
    r = ev.main(["--generator", str(gen_path), "--corpus", str(corpus_path), "--normative", str(norm_path),
                 "--out", str(out)])
    text = capsys.readouterr().out
    assert "all 3 corpus subjects" in r["test_subjects_how"] and "SYNTHETIC-FROM-NORMATIVE" in text
    for row in r["held_out"]:
        np.testing.assert_allclose(row["rmse_deg"], 5.0, atol=1e-3)  # every angle shifted by 5 deg
        assert not any(row["passed"])                                   # 5 deg > the tiny spread within a class
    assert not r["targets"]["held_out_rmse_below_between_cycle_sd"]["passed"]
    assert "FAIL" in text
    for name in ("evaluation.md", "evaluation.json", ev.FIGURE_NAME, "run.json"):
        assert (out / name).is_file()
    assert json.loads((out / "evaluation.json").read_text())["corpus"]["synthetic"] is True
    assert (out / ev.FIGURE_NAME).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_class_without_test_cycles_and_training_subject_warning(tiny_generator):
    gen = reference.Generator(tiny_generator.params, tiny_generator.stats, tiny_generator.config,
                              {"test_subjects": ["S01", "S02"], "train_subjects": ["S02"]})
    corpus = corpus_from_generator(gen)
    corpus = corpus.select(~((np.isin(corpus.subject, ["S01", "S02"])) & np.char.startswith(
        corpus.trial.astype(str), "VeryFast_")))
    r = ev.evaluate_generator(gen, corpus, normative_from_generator(gen)[0])
    assert "WARNING: 1 of them were used in training" in r["test_subjects_how"]
    very_fast = [row for row in r["held_out"] if row["speed_class"] == "VeryFast"][0]
    assert very_fast["n_test_cycles"] == 0 and very_fast["passed"] is None
    t = r["targets"]["held_out_rmse_below_between_cycle_sd"]
    assert t["classes_without_test_cycles"] == ["VeryFast"] and t["n_checks"] == 4 * N_JOINTS
    text = json.dumps(ev._json_safe(r), allow_nan=False)  # strict JSON: NaN became null
    assert json.loads(text)["held_out"][-1]["rmse_deg"] == [None] * N_JOINTS
    assert "n/a" in ev.format_report(r)
