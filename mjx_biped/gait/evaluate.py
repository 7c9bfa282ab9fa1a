"""Evaluate a gait generator against gait data and the Schwartz 2008 normative curves.

    python -m mjx_biped.gait.evaluate [--generator FILE] [--corpus FILE] [--normative FILE] [--out DIR]

Defaults: the shipped generator (``assets/gait/generator.msgpack``), the shipped synthetic-from-normative
corpus, the shipped normative file; ``--out`` defaults to a fresh temporary directory (printed). It prints,
and writes into ``--out`` as ``evaluation.md``, ``evaluation.json`` and ``generated_vs_data.png``:

(a) Held-out joint-angle RMSE (degrees) per joint and speed class, over the cycles of the *test subjects*
    (from the generator's metadata when they are in the corpus, else all subjects; the report says which),
    the generator evaluated at each cycle's own speed and leg lengths. Next to it the data's between-cycle SD
    (pointwise SD over all of the class's cycles, RMS over phase) and between-subject SD (pointwise SD of the
    subjects' mean cycles, RMS over phase), both over all subjects of the corpus. Predicting every cycle by
    the class-mean curve would give an RMSE equal to the between-cycle SD (ddof 0), so the target
    "RMSE < between-cycle SD" says the generator explains more than the class mean does.
(b) Cadence (steps/min = 120 / cycle period) the reference implies at each test cycle's speed and legs,
    against the cycles' own cadence, per class.
(c) For the normative data: the generated cycle at each class's mean dimensionless speed for a leg length of
    0.90 m (both legs; speed = v* sqrt(g L)) against the normative mean curve (RMSE per joint, target
    <= 2 deg), and the implied cadence against the normative cadence for that leg length.
(d) The figure: generated cycles against the data (class mean +- 1 SD) at the five speed classes.

Speed classes: the corpus's own label when every trial name starts with a normative class name
(``<class>_<n>``, as the synthetic-from-normative corpus), else each cycle's dimensionless speed
v / sqrt(g L) (mean of both legs) binned at the midpoints between the Schwartz 2008 class means.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mjx_biped.gait import normative as normative_mod
from mjx_biped.gait import reference
from mjx_biped.gait.conventions import GAIT_JOINTS
from mjx_biped.gait.cycles import N_SAMPLES, GaitCorpus
from mjx_biped.provenance import write_run_info

MID_LEG_LENGTH_M = 0.90
NORMATIVE_TARGET_DEG = 2.0
FIGURE_NAME = "generated_vs_data.png"
SYNTHETIC_LABEL = "synthetic-from-normative"


# ----------------------------------------------------------------------------------------------------------
# Metrics (numpy, all angles in radians in, degrees out)
# ----------------------------------------------------------------------------------------------------------

def rmse_per_joint_deg(pred_rad, data_rad) -> np.ndarray:
    """RMSE over cycles and phase samples, per joint: ``[..., 32, 6]`` x2 -> ``[6]`` degrees."""
    err = np.asarray(pred_rad, np.float64) - np.asarray(data_rad, np.float64)
    if err.size == 0:
        return np.full(len(GAIT_JOINTS), np.nan)
    return np.rad2deg(np.sqrt(np.mean(err.reshape(-1, err.shape[-1]) ** 2, axis=0)))


def between_cycle_sd_deg(cycles_rad) -> np.ndarray:
    """Pointwise SD over cycles (ddof 0), RMS over phase: ``[n, 32, 6]`` -> ``[6]`` degrees.

    Equals the RMSE of predicting every cycle by the mean cycle."""
    cycles = np.asarray(cycles_rad, np.float64)
    if len(cycles) < 2:
        return np.full(cycles.shape[-1], np.nan)
    return np.rad2deg(np.sqrt(np.mean(np.var(cycles, axis=0), axis=0)))


def between_subject_sd_deg(cycles_rad, subject) -> np.ndarray:
    """Pointwise SD (ddof 1) of the subjects' mean cycles, RMS over phase: ``[6]`` degrees (NaN if < 2)."""
    cycles = np.asarray(cycles_rad, np.float64)
    subject = np.asarray(subject)
    names = sorted(set(subject.tolist()))
    if len(names) < 2:
        return np.full(cycles.shape[-1], np.nan)
    means = np.stack([cycles[subject == s].mean(axis=0) for s in names])
    return np.rad2deg(np.sqrt(np.mean(np.var(means, axis=0, ddof=1), axis=0)))


def cadence_steps_per_min(period_s) -> np.ndarray:
    """A gait cycle (stride) holds two steps."""
    return 120.0 / np.asarray(period_s, np.float64)


def assign_speed_classes(corpus: GaitCorpus, norm: normative_mod.NormativeGait | None,
                         classes=normative_mod.SPEED_CLASSES):
    """Each cycle's speed class and how it was found (see the module docstring)."""
    if norm is not None:
        classes = tuple(norm.classes)
    labels = np.array([t.rsplit("_", 1)[0] for t in corpus.trial])
    if len(corpus) and all(lab in classes for lab in labels):
        return labels, "the corpus's own class label (trial name '<class>_<n>')"
    if norm is None:
        raise ValueError("the corpus carries no speed-class labels in its trial names and no normative file is "
                         "available to bin the cycles by dimensionless speed")
    v_star = normative_mod.dimensionless_speed(corpus.speed_mps, corpus.leg_length_m.mean(axis=1))
    edges = 0.5 * (norm.speed_star_mean[1:] + norm.speed_star_mean[:-1])
    labels = np.array(norm.classes)[np.searchsorted(edges, v_star)]
    return labels, ("v/sqrt(gL) (mean leg length) binned at the midpoints between the Schwartz 2008 class means "
                    + ", ".join(f"{e:.3f}" for e in edges))


def predict(gen: reference.Generator, speed_mps, leg_lengths_m):
    """Generated cycles ``[n, 32, 6]`` (rad) and periods ``[n]`` (s), numpy."""
    cyc, period = jax.jit(reference.cycle)(gen, jnp.asarray(speed_mps, jnp.float32),
                                           jnp.asarray(leg_lengths_m, jnp.float32))
    return np.asarray(cyc, np.float64), np.asarray(period, np.float64)


def select_test_subjects(gen: reference.Generator, corpus: GaitCorpus):
    listed = list(gen.metadata.get("test_subjects") or [])
    present = [s for s in listed if s in set(corpus.subjects)]
    if present:
        return present, (f"test subjects from the generator metadata ({len(present)} of {len(listed)} "
                         f"present in the corpus): never seen in training or early stopping")
    why = (f"none of the generator's {len(listed)} test subjects is in this corpus" if listed
           else "the generator metadata lists no test subjects")
    return corpus.subjects, f"all {len(corpus.subjects)} corpus subjects ({why})"


# ----------------------------------------------------------------------------------------------------------
# The evaluation
# ----------------------------------------------------------------------------------------------------------

def evaluate_generator(gen: reference.Generator, corpus: GaitCorpus, norm: normative_mod.NormativeGait | None,
                       leg_length_m: float = MID_LEG_LENGTH_M, corpus_sha256: str | None = None) -> dict:
    """All numbers of the report as a JSON-able dict (see the module docstring)."""
    labels, class_how = assign_speed_classes(corpus, norm)
    classes = list(norm.classes) if norm is not None else [c for c in normative_mod.SPEED_CLASSES
                                                            if c in set(labels.tolist())]
    test_subjects, test_how = select_test_subjects(gen, corpus)
    trained_on = set(gen.metadata.get("train_subjects") or []) | set(gen.metadata.get("val_subjects") or [])
    if trained_on & set(test_subjects):
        test_how += (f"; WARNING: {len(trained_on & set(test_subjects))} of them were used in training or early "
                     f"stopping, so these errors are not held-out errors")
    is_test = np.isin(corpus.subject, test_subjects)
    pred, pred_period = predict(gen, corpus.speed_mps, corpus.leg_length_m)
    baseline = None
    if norm is not None:  # the normative mean interpolated at each cycle's v* (for a corpus drawn from it: the
        # generating mean, i.e. the noise floor of any predictor)
        v_star = normative_mod.dimensionless_speed(corpus.speed_mps, corpus.leg_length_m.mean(axis=1))
        baseline = normative_mod.bilateral_cycle(norm.curves_at(v_star)[0])

    held_out, cadence = [], []
    for name in classes:
        in_class = labels == name
        sel = in_class & is_test
        rmse = rmse_per_joint_deg(pred[sel], corpus.cycles_rad[sel])
        sd_cycle = between_cycle_sd_deg(corpus.cycles_rad[in_class])
        sd_subject = between_subject_sd_deg(corpus.cycles_rad[in_class], corpus.subject[in_class])
        held_out.append(dict(
            speed_class=name, n_test_cycles=int(sel.sum()), n_test_subjects=len(set(corpus.subject[sel].tolist())),
            n_class_cycles=int(in_class.sum()), n_class_subjects=len(set(corpus.subject[in_class].tolist())),
            speed_mps_mean=float(np.mean(corpus.speed_mps[sel])) if sel.any() else None,
            rmse_deg=rmse.tolist(),
            normative_at_speed_rmse_deg=(rmse_per_joint_deg(baseline[sel], corpus.cycles_rad[sel]).tolist()
                                         if baseline is not None else None),
            between_cycle_sd_deg=sd_cycle.tolist(), between_subject_sd_deg=sd_subject.tolist(),
            passed=[bool(r < s) for r, s in zip(rmse, sd_cycle)] if sel.any() else None))
        data_cad, gen_cad = cadence_steps_per_min(corpus.period_s[sel]), cadence_steps_per_min(pred_period[sel])
        cadence.append(dict(
            speed_class=name, n_test_cycles=int(sel.sum()),
            data_steps_per_min_mean=float(data_cad.mean()) if sel.any() else None,
            data_steps_per_min_sd=float(data_cad.std(ddof=1)) if sel.sum() > 1 else None,
            generated_steps_per_min_mean=float(gen_cad.mean()) if sel.any() else None,
            error_steps_per_min_mean=float((gen_cad - data_cad).mean()) if sel.any() else None,
            error_steps_per_min_rms=float(np.sqrt(np.mean((gen_cad - data_cad) ** 2))) if sel.any() else None,
            period_error_pct_rms=float(100 * np.sqrt(np.mean((pred_period[sel] / corpus.period_s[sel] - 1) ** 2)))
            if sel.any() else None))
    rows_done = [r for r in held_out if r["passed"] is not None]
    report = dict(
        generator=dict(config=dict(vars(gen.config)), metadata={k: v for k, v in gen.metadata.items()
                                                                 if not k.endswith("_subjects")}),
        corpus=dict(source=corpus.metadata.get("source"), synthetic=bool(corpus.metadata.get("synthetic")),
                    n_cycles=len(corpus), n_subjects=len(corpus.subjects), sha256=corpus_sha256,
                    same_as_training_corpus=(corpus_sha256 is not None
                                             and corpus_sha256 == gen.metadata.get("corpus_sha256"))),
        joints=list(GAIT_JOINTS), classes=classes, class_assignment=class_how,
        test_subjects=list(test_subjects), test_subjects_how=test_how,
        held_out=held_out, cadence=cadence,
        targets=dict(held_out_rmse_below_between_cycle_sd=dict(
            passed=bool(rows_done) and all(all(r["passed"]) for r in rows_done),
            n_pass=int(sum(sum(r["passed"]) for r in rows_done)), n_checks=int(sum(len(r["passed"]) for r in rows_done)),
            classes_without_test_cycles=[r["speed_class"] for r in held_out if r["passed"] is None])),
    )
    if baseline is not None and rows_done:  # how the same target scores the normative-at-speed baseline
        report["targets"]["held_out_rmse_below_between_cycle_sd"]["baseline_n_pass"] = int(sum(
            sum(b < s for b, s in zip(r["normative_at_speed_rmse_deg"], r["between_cycle_sd_deg"]))
            for r in rows_done))
    if norm is not None:
        report["normative"] = evaluate_normative(gen, norm, leg_length_m)
        n = report["normative"]
        report["targets"]["normative_mean_within_2_deg"] = dict(
            passed=all(all(r["passed"]) for r in n["per_class"]),
            n_pass=int(sum(sum(r["passed"]) for r in n["per_class"])),
            n_checks=int(sum(len(r["passed"]) for r in n["per_class"])),
            max_rmse_deg=float(max(max(r["rmse_deg"]) for r in n["per_class"])))
    return report


def evaluate_normative(gen: reference.Generator, norm: normative_mod.NormativeGait,
                       leg_length_m: float = MID_LEG_LENGTH_M) -> dict:
    """(c): generated cycle at each class's mean v* for legs of ``leg_length_m`` vs the normative mean curve."""
    speed = normative_mod.froude_speed_mps(norm.speed_star_mean, leg_length_m)
    cyc, period = predict(gen, speed, np.full((len(speed), 2), leg_length_m))
    to_spm = 60.0 * np.sqrt(normative_mod.GRAVITY_MPS2 / leg_length_m)  # dimensionless cadence -> steps/min
    rows = []
    for i, name in enumerate(norm.classes):
        rmse = rmse_per_joint_deg(cyc[i], norm.mean_cycle_rad(name))
        rows.append(dict(
            speed_class=name, speed_star=float(norm.speed_star_mean[i]), speed_mps=float(speed[i]),
            rmse_deg=rmse.tolist(), normative_sd_rms_deg=np.rad2deg(
                np.sqrt(np.mean(norm.sd_cycle_rad(name) ** 2, axis=0))).tolist(),
            passed=[bool(r <= NORMATIVE_TARGET_DEG) for r in rmse],
            generated_steps_per_min=float(cadence_steps_per_min(period[i])),
            normative_steps_per_min_mean=float(norm.cadence_star_mean[i] * to_spm),
            normative_steps_per_min_sd=float(norm.cadence_star_sd[i] * to_spm)))
    return dict(leg_length_m=leg_length_m, target_rmse_deg=NORMATIVE_TARGET_DEG, per_class=rows,
                source=norm.metadata.get("source"))


# ----------------------------------------------------------------------------------------------------------
# Report text and figure
# ----------------------------------------------------------------------------------------------------------

def _f(x, fmt="{:.2f}"):
    return "n/a" if x is None or (isinstance(x, float) and not np.isfinite(x)) else fmt.format(x)


def _pf(ok):
    return "n/a" if ok is None else ("PASS" if ok else "FAIL")


def _json_safe(x):
    """NaN / inf -> None (strict JSON), recursively."""
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def format_report(r: dict) -> str:
    joints = r["joints"]
    synthetic = r["corpus"]["synthetic"]
    out = [f"# Gait generator evaluation{' (' + SYNTHETIC_LABEL + ' corpus)' if synthetic else ''}", ""]
    g = r["generator"]
    out += [f"- generator: {g.get('path', '?')}  ({g['config']['hidden_layers']} x {g['config']['width']} "
            f"{g['config']['activation']}, lr {g['config']['learning_rate']:g}, batch {g['config']['batch_size']})",
            f"- corpus: {r['corpus'].get('path', '?')}: {r['corpus']['n_cycles']} cycles, "
            f"{r['corpus']['n_subjects']} subjects, source: {r['corpus']['source']}"
            f"{' — ' + SYNTHETIC_LABEL.upper() + ' (drawn, not measured)' if synthetic else ''}; "
            f"{'the' if r['corpus']['same_as_training_corpus'] else 'NOT the'} corpus the generator was trained on",
            f"- held-out cycles: {r['test_subjects_how']}: {', '.join(r['test_subjects'])}",
            f"- speed classes: {r['class_assignment']}", ""]

    out += ["## (a) Held-out RMSE per joint (deg) vs the data's between-cycle SD (between-subject SD)", "",
            "Each cell: RMSE / between-cycle SD (between-subject SD), PASS if RMSE < between-cycle SD. SDs over "
            "all of the class's cycles and subjects.", "",
            "| class | n test cycles | " + " | ".join(joints) + " |",
            "|---|---|" + "---|" * len(joints)]
    for row in r["held_out"]:
        cells = []
        for j in range(len(joints)):
            ok = None if row["passed"] is None else row["passed"][j]
            cells.append(f"{_f(row['rmse_deg'][j])} / {_f(row['between_cycle_sd_deg'][j])} "
                         f"({_f(row['between_subject_sd_deg'][j])}) {_pf(ok)}")
        out.append(f"| {row['speed_class']} | {row['n_test_cycles']} | " + " | ".join(cells) + " |")
    if any(row["normative_at_speed_rmse_deg"] is not None for row in r["held_out"]):
        out += ["", "Baseline on the same held-out cycles: RMSE (deg) of the Schwartz 2008 mean curve interpolated at "
                "each cycle's v/sqrt(gL)" + (" — for this corpus, drawn around exactly that curve, the noise floor of "
                "any predictor of (speed, leg lengths)" if synthetic else "") + "; ratio = generator RMSE / baseline.",
                "", "| class | " + " | ".join(joints) + " |", "|---|" + "---|" * len(joints)]
        for row in r["held_out"]:
            b = row["normative_at_speed_rmse_deg"]
            out.append(f"| {row['speed_class']} | " + " | ".join(
                f"{_f(b[j])} (x{_f(row['rmse_deg'][j] / b[j] if b[j] else None)})" for j in range(len(joints))) + " |")
    t = r["targets"]["held_out_rmse_below_between_cycle_sd"]
    out += ["", f"**Target held-out RMSE < between-cycle SD (every joint and class): {_pf(t['passed'])}** "
            f"({t['n_pass']}/{t['n_checks']} cells)"
            + (f"; no test cycles in {t['classes_without_test_cycles']}" if t["classes_without_test_cycles"] else "")
            + (f". The normative-at-speed baseline above scores {t['baseline_n_pass']}/{t['n_checks']} on the same "
               f"target" if "baseline_n_pass" in t else ""), ""]

    out += ["## (b) Cadence (steps/min) the reference implies vs the data (held-out cycles)", "",
            "| class | n | data mean | data SD | generated mean | mean error | RMS error | period RMS error % |",
            "|---|---|---|---|---|---|---|---|"]
    for c in r["cadence"]:
        out.append(f"| {c['speed_class']} | {c['n_test_cycles']} | {_f(c['data_steps_per_min_mean'], '{:.1f}')} | "
                   f"{_f(c['data_steps_per_min_sd'], '{:.1f}')} | {_f(c['generated_steps_per_min_mean'], '{:.1f}')} | "
                   f"{_f(c['error_steps_per_min_mean'], '{:+.1f}')} | {_f(c['error_steps_per_min_rms'], '{:.1f}')} | "
                   f"{_f(c['period_error_pct_rms'], '{:.1f}')} |")
    out.append("")

    if "normative" in r:
        n = r["normative"]
        out += [f"## (c) Generated cycle vs the Schwartz 2008 normative mean (legs {n['leg_length_m']:.2f} m, "
                f"speed = v* sqrt(g L))", "",
                f"Each cell: RMSE deg (normative SD, RMS over phase), PASS if RMSE <= {n['target_rmse_deg']:g} deg.", "",
                "| class | v* | speed m/s | " + " | ".join(joints) + " | cadence gen | cadence normative (SD) |",
                "|---|---|---|" + "---|" * len(joints) + "---|---|"]
        for row in n["per_class"]:
            cells = [f"{_f(row['rmse_deg'][j])} ({_f(row['normative_sd_rms_deg'][j], '{:.1f}')}) {_pf(row['passed'][j])}"
                     for j in range(len(joints))]
            out.append(f"| {row['speed_class']} | {row['speed_star']:.3f} | {row['speed_mps']:.2f} | "
                       + " | ".join(cells) + f" | {row['generated_steps_per_min']:.1f} | "
                       f"{row['normative_steps_per_min_mean']:.1f} ({row['normative_steps_per_min_sd']:.1f}) |")
        t = r["targets"]["normative_mean_within_2_deg"]
        out += ["", f"**Target generated cycle within {n['target_rmse_deg']:g} deg RMSE of the normative mean "
                f"(every joint and class): {_pf(t['passed'])}** ({t['n_pass']}/{t['n_checks']} cells, max "
                f"{t['max_rmse_deg']:.2f} deg)", ""]
    else:
        out += ["## (c) Normative comparison: skipped (no normative file)", ""]
    if "figure" in r:
        out += [f"## (d) Figure: {r['figure']}", ""]
    return "\n".join(out)


def plot_generated_vs_data(gen: reference.Generator, corpus: GaitCorpus, labels, classes,
                           norm: normative_mod.NormativeGait | None, path: Path, title: str) -> Path:
    """Rows: speed classes; columns: joints. Grey band: the corpus class mean +- 1 SD (all cycles); red: the
    generator at the class's mean speed and mean leg lengths; blue dashed: the normative mean (if any)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pct = np.arange(N_SAMPLES + 1) * 100.0 / N_SAMPLES
    close = lambda a: np.concatenate([a, a[..., :1, :]], axis=-2)  # noqa: E731  periodic closure at 100 %
    fig, axes = plt.subplots(len(classes), len(GAIT_JOINTS), figsize=(18, 2.6 * len(classes) + 1.2),
                             sharex=True, sharey="col", squeeze=False)
    for i, name in enumerate(classes):
        sel = labels == name
        if not sel.any():
            for ax in axes[i]:
                ax.text(0.5, 0.5, "no cycles", ha="center", transform=ax.transAxes)
            continue
        data = np.rad2deg(close(corpus.cycles_rad[sel]))
        mean, sd = data.mean(axis=0), data.std(axis=0)
        speed, legs = float(corpus.speed_mps[sel].mean()), corpus.leg_length_m[sel].mean(axis=0)
        g, period = predict(gen, [speed], legs[None])
        g = np.rad2deg(close(g[0]))
        for j, joint in enumerate(GAIT_JOINTS):
            ax = axes[i, j]
            ax.fill_between(pct, mean[:, j] - sd[:, j], mean[:, j] + sd[:, j], color="0.6", alpha=0.45,
                            label="data mean ± 1 SD")
            ax.plot(pct, mean[:, j], color="k", lw=1.0, label="data mean")
            if norm is not None and name in norm.classes:
                ax.plot(pct, np.rad2deg(close(norm.mean_cycle_rad(name)))[:, j], color="tab:blue", lw=1.0, ls="--",
                        label="Schwartz 2008 mean")
            ax.plot(pct, g[:, j], color="tab:red", lw=1.6, label="generated")
            if i == 0:
                ax.set_title(joint.replace("_", " ") + " (deg, robot conv.)", fontsize=9)
            if j == 0:
                ax.set_ylabel(f"{name}\n{speed:.2f} m/s, {120 / period[0]:.0f} steps/min\n"
                              f"(data {cadence_steps_per_min(corpus.period_s[sel]).mean():.0f})", fontsize=8)
            if i == len(classes) - 1:
                ax.set_xlabel("% gait cycle (right foot strike = 0)")
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# ----------------------------------------------------------------------------------------------------------
# CLI
# ----------------------------------------------------------------------------------------------------------

def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--generator", type=Path, default=reference.DEFAULT_GENERATOR)
    p.add_argument("--corpus", type=Path, default=None,
                   help="corpus to report (a)/(b) for (default: the shipped synthetic-from-normative corpus)")
    p.add_argument("--normative", type=Path, default=normative_mod.NORMATIVE_PATH,
                   help="Schwartz 2008 compact file for (c) and speed-class binning")
    p.add_argument("--leg-length-m", type=float, default=MID_LEG_LENGTH_M)
    p.add_argument("--out", type=Path, default=None, help="output directory (default: a new temporary directory)")
    args = p.parse_args(argv)
    t0 = time.time()

    gen = reference.Generator.load(args.generator)
    corpus_path = args.corpus or normative_mod.CORPUS_PATH
    corpus = GaitCorpus.load(corpus_path)
    sha = hashlib.sha256(Path(corpus_path).read_bytes()).hexdigest()
    norm = None
    if args.normative.is_file():
        norm = normative_mod.load_normative(args.normative)
    else:
        print(f"note: normative file {args.normative} not found; (c) is skipped", file=sys.stderr)
    out = args.out or Path(tempfile.mkdtemp(prefix="mjx_biped_gait_eval_"))
    out.mkdir(parents=True, exist_ok=True)

    report = evaluate_generator(gen, corpus, norm, args.leg_length_m, corpus_sha256=sha)
    report["generator"]["path"] = str(args.generator)
    report["corpus"]["path"] = str(corpus_path)
    labels, _ = assign_speed_classes(corpus, norm)
    tag = f"{SYNTHETIC_LABEL} corpus" if report["corpus"]["synthetic"] else "corpus"
    fig = plot_generated_vs_data(gen, corpus, labels, report["classes"], norm, out / FIGURE_NAME,
                                 f"Generated gait cycles vs data ({tag}: {Path(corpus_path).name}; "
                                 f"generator {Path(args.generator).name})")
    report["figure"] = str(fig)
    text = format_report(report)
    print(text)
    (out / "evaluation.md").write_text(text + "\n")
    (out / "evaluation.json").write_text(json.dumps(_json_safe(report), indent=1, default=str, allow_nan=False))
    write_run_info(out / "run.json", {"generator": str(args.generator), "corpus": str(corpus_path),
                                      "normative": str(args.normative), "leg_length_m": args.leg_length_m})
    print(f"\nwrote {out / 'evaluation.md'}, {out / 'evaluation.json'}, {fig} ({time.time() - t0:.1f} s)")
    return report


if __name__ == "__main__":
    main()
