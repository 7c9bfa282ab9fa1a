"""Table 1 (markdown and CSV) and the paper's figures (PNG) from stored evaluation results.

Table 1: one row per evaluated policy (our measurements), then, where several checkpoints of one
configuration were evaluated, a "mean +- SD over n seeds" row per configuration, then the paper's published
values in separate rows labelled "paper: ...". The columns are the paper's: velocity difference MSE
(velocity demo), success on rotation, NP0, NP1 and range on NP0, NP1 (``mjx_biped.eval.metrics`` defines
them). A value is blank when its demo was not run.

Figures: ``velocity.png`` (realised vs commanded speed, y = x and the +-10 % band), ``rotation.png`` (success
vs ramp angle), ``noisy_range_NP0.png`` / ``noisy_range_NP1.png`` (average maximum range vs amplitude; one
panel per resolution beside the average), ``noisy_speed.png`` (success vs commanded speed, NP0 and NP1),
``noisy_planes.png`` (the terrain profiles), ``tracking.png``
(desired vs actual speed), ``joints.png`` (joint angles vs gait phase at 1.2 m/s against the gait data and
the generator's reference; mean +- SD over seeds where a configuration has several checkpoints, otherwise
over the cycles of the trials).
"""

from __future__ import annotations

import collections
import csv
import json
import math
import warnings
from pathlib import Path

import numpy as np

from mjx_biped.eval import imitation
from mjx_biped.eval import metrics as M

COLUMNS = (  # (key, header, source demo, scalar name)
    ("velocity_mse", "Velocity Difference MSE (lower better)", "velocity", "velocity_mse"),
    ("success_rotation", "Success (Rotation)", "rotation", "success_rotation"),
    ("success_np0", "Success (NP0)", "noisy", "success_NP0"),
    ("success_np1", "Success (NP1)", "noisy", "success_NP1"),
    ("range_np0", "Range (NP0) m", "noisy", "range_NP0"),
    ("range_np1", "Range (NP1) m", "noisy", "range_NP1"),
)

# Imitation beside the paper's six (the paper gives no such numbers): the joints demo at 1.2 m/s, RMSE of the
# phase-binned mean gait against the generator's reference (mean of both legs), and the mean |torso pitch|.
_H = imitation.speed_key(imitation.HEADLINE_SPEED_MPS)
IMITATION_COLUMNS = (
    ("imitation_hip_deg", f"Hip RMSE vs ref (deg, {_H})", "joints", f"ref_hip_rmse_deg_{_H}"),
    ("imitation_knee_deg", f"Knee RMSE vs ref (deg, {_H})", "joints", f"ref_knee_rmse_deg_{_H}"),
    ("imitation_ankle_deg", f"Ankle RMSE vs ref (deg, {_H})", "joints", f"ref_ankle_rmse_deg_{_H}"),
    ("torso_pitch_deg", f"Mean abs torso pitch (deg, {_H})", "joints", f"torso_pitch_mean_abs_deg_{_H}"),
)
ALL_COLUMNS = COLUMNS + IMITATION_COLUMNS

# The paper's Table 1, as published (paper.tex, tab:full_performance_comparison). Never mixed with ours.
PAPER_TABLE1 = {
    "Configuration 1": (0.030900, 0.923, 0.654, 0.826, 8.057, 8.586),
    "Configuration 2": (0.037228, 0.776, 0.416, 0.501, 7.779, 8.204),
    "Configuration 3": (0.052145, 0.843, 0.455, 0.562, 6.226, 6.665),
    "Configuration 1 (Decay alpha=0.25)": (0.003632, 0.853, 0.465, 0.584, 6.644, 7.002),
    "Configuration 1 (Decay alpha=0.5)": (0.029028, 0.962, 0.471, 0.598, 6.297, 6.847),
    "Configuration 1 (No RSI)": (0.060353, 0.839, 0.562, 0.531, 7.599, 6.409),
    "CMA-ES SIMBICON": (0.154848, 0.401, 0.163, 0.163, 1.693, 1.693),
    "PPO Baseline": (0.004076, 0.951, 0.465, 0.680, 7.349, 8.869),
}
# Our configuration names (mjx_biped.ppo.configs.CONFIGS) -> the paper's row.
PAPER_ROW_OF = {"config1": "Configuration 1", "config2": "Configuration 2", "config3": "Configuration 3",
                "decay025": "Configuration 1 (Decay alpha=0.25)", "decay05": "Configuration 1 (Decay alpha=0.5)",
                "norsi": "Configuration 1 (No RSI)", "ppo_baseline": "PPO Baseline", "simbicon": "CMA-ES SIMBICON",
                "config1_rough": "Configuration 1"}   # Configuration 1 trained on other ground (not in the paper)
LOWER_IS_BETTER = {"velocity_mse"}


def row_values(results: dict) -> dict:
    """Table-1 values of one policy's results (NaN where the demo was not run)."""
    out = {}
    for key, _, demo, scalar in ALL_COLUMNS:
        out[key] = float(results[demo]["scalars"].get(scalar, math.nan)) if demo in results else math.nan
    return out


# Training-config fields that do not change what is trained (a run's bookkeeping) and the seed: checkpoints whose
# configs differ in nothing else are seeds of one configuration.
_NOT_THE_RECIPE = ("seed", "checkpoint_every_updates", "keep_checkpoints", "log_every_updates", "checkpoint_env_state")


def _recipe(train_config: dict) -> str:
    """What was trained, as a string. A config that records its environment, network and PPO settings describes the
    training by them, so its name (a label: ``config1`` trained by a preset with environment overrides, or the
    variant ``config1+...`` that spells the same overrides) is left out; a config without them keeps its name."""
    drop = _NOT_THE_RECIPE + (("name",) if all(k in train_config for k in ("env", "network", "ppo")) else ())
    return json.dumps({k: v for k, v in train_config.items() if k not in drop}, sort_keys=True, default=str)


def seed_group_key(res: dict) -> tuple[str, str]:
    """Policies with equal keys are seeds of one recipe on the same grids: (training config without
    ``_NOT_THE_RECIPE``, evaluation config). Table rows and figures aggregate over it."""
    meta = res.get("_meta", {})
    return _recipe(meta.get("train_config", {})), json.dumps(meta.get("eval_config", {}), sort_keys=True)


def seed_groups(all_results: dict, demo: str | None = None) -> dict:
    """{name: [(label, results), ...]} in insertion order, one entry per seed group (``seed_group_key``) of the
    policies having ``demo`` (all policies if None). The name is the first member's configuration group, or its
    label where that group name also names another recipe (two recipes are not two seeds)."""
    by_key = {}
    for label, res in all_results.items():
        if demo is None or demo in res:
            by_key.setdefault(seed_group_key(res), []).append((label, res))
    def group_of(members):
        label, res = members[0]
        return res.get("_meta", {}).get("group", label)
    n_keys_of_group = collections.Counter(group_of(m) for m in by_key.values())
    out = {}
    for members in by_key.values():
        name = group_of(members)
        if n_keys_of_group[name] > 1:
            name = members[0][0] if len(members) == 1 else f"{name}, recipe of {members[0][0]}"
        out[name] = members
    return out


def table_rows(all_results: dict) -> list[dict]:
    """Rows: ours (one per policy), a mean +- SD row per configuration evaluated with several seeds (policies
    whose training configs differ only in the seed, ``_NOT_THE_RECIPE``, evaluated on the same grids), the
    paper's. A row of a ``--quick`` evaluation is labelled so and never compared with the paper."""
    rows = []
    for label, res in all_results.items():
        meta = res.get("_meta", {})
        vals = row_values(res)
        tc = meta.get("train_config", {})
        cfg_name = tc.get("name")
        quick = bool(meta.get("eval_config", {}).get("quick", False))
        rows.append({"row": label + (" (quick grid)" if quick else ""), "kind": "ours",
                     "configuration": meta.get("group", ""), "paper_row": "" if quick else
                     PAPER_ROW_OF.get(cfg_name, ""), "n": 1, **vals, **{k + "_sd": math.nan for k in vals}})
    for g, group in seed_groups(all_results).items():
        if len(group) < 2:
            continue
        values = [row_values(res) for _, res in group]
        names = [res.get("_meta", {}).get("train_config", {}).get("name") for _, res in group]
        quick = bool(group[0][1].get("_meta", {}).get("eval_config", {}).get("quick", False))
        paper_row = "" if quick else next((PAPER_ROW_OF[n] for n in names if n in PAPER_ROW_OF), "")
        agg = {}
        for key, *_ in ALL_COLUMNS:
            v = np.array([m[key] for m in values], float)
            agg[key] = float(np.nanmean(v)) if np.isfinite(v).any() else math.nan
            agg[key + "_sd"] = float(np.nanstd(v, ddof=1)) if np.isfinite(v).sum() > 1 else math.nan
        rows.append({"row": f"{g}: mean +- SD over {len(group)} seeds", "kind": "ours (mean over seeds)",
                     "configuration": g, "paper_row": paper_row, "n": len(group), **agg})
    for name, vals in PAPER_TABLE1.items():
        rows.append({"row": f"paper: {name}", "kind": "paper (published)", "configuration": name,
                     "paper_row": name, "n": "", **{c[0]: math.nan for c in ALL_COLUMNS},
                     **{c[0]: v for c, v in zip(COLUMNS, vals)}, **{c[0] + "_sd": math.nan for c in ALL_COLUMNS}})
    return rows


def compare_to_paper(row: dict) -> dict:
    """For one of our rows: per column "better" / "worse" / "equal" than the paper's row, or "" if none."""
    paper = PAPER_TABLE1.get(row.get("paper_row", ""))
    out = {}
    for (key, *_), p in zip(COLUMNS, paper or [math.nan] * len(COLUMNS)):
        v = row.get(key, math.nan)
        if paper is None or not math.isfinite(v):
            out[key] = ""
        elif v == p:
            out[key] = "equal"
        else:
            out[key] = "better" if (v < p) == (key in LOWER_IS_BETTER) else "worse"
    return out


def _fmt(v, sd=math.nan, key=""):
    if v == "" or v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    digits = 6 if key == "velocity_mse" else (1 if key.endswith("_deg") else 3)
    s = f"{v:.{digits}f}"
    return s + (f" +- {sd:.{digits}f}" if isinstance(sd, float) and math.isfinite(sd) else "")


def write_table1(all_results: dict, out_dir) -> tuple[Path, Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = table_rows(all_results)
    csv_path = out_dir / "table1.csv"
    fields = ["row", "kind", "configuration", "paper_row", "n"] + [c[0] for c in ALL_COLUMNS] + \
        [c[0] + "_sd" for c in ALL_COLUMNS] + [c[0] + "_vs_paper" for c in COLUMNS]
    with open(csv_path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        for r in rows:
            cmp = compare_to_paper(r) if r["kind"] != "paper (published)" else {}
            w.writerow({**{k: r.get(k, "") for k in fields if not k.endswith("_vs_paper")},
                        **{c[0] + "_vs_paper": cmp.get(c[0], "") for c in COLUMNS}})
    md = ["| Configuration | " + " | ".join(c[1] for c in ALL_COLUMNS) + " |",
          "|---|" + "---:|" * len(ALL_COLUMNS)]
    for r in rows:
        cmp = compare_to_paper(r) if r["kind"] != "paper (published)" else {}
        cells = []
        for key, *_ in COLUMNS:
            s = _fmt(r.get(key, math.nan), r.get(key + "_sd", math.nan), key)
            mark = {"better": " (beats paper)", "worse": "", "equal": ""}.get(cmp.get(key, ""), "")
            cells.append(s + mark)
        for key, *_ in IMITATION_COLUMNS:
            cells.append(_fmt(r.get(key, math.nan), r.get(key + "_sd", math.nan), key))
        label = r["row"] if r["kind"] != "paper (published)" else f"*{r['row']}*"
        md.append(f"| {label} | " + " | ".join(cells) + " |")
    md += ["", "Rows in *italics* are the paper's published values (paper.tex, Table 1), not measurements of "
               "this project. \"(beats paper)\" marks our values better than the paper's row for the same "
               "configuration. The last four columns (not in the paper) measure imitation: the joints demo at "
               f"{imitation.HEADLINE_SPEED_MPS:g} m/s on flat ground, RMSE of the phase-binned mean gait against "
               "the generator's reference (mean of both legs) and the mean |torso pitch|; the other speeds and "
               "the RMSE against the gait data are in each policy's results.json. Metric definitions: "
               "`mjx_biped/eval/metrics.py`, `mjx_biped/eval/imitation.py`."]
    if any(r["row"].endswith("(quick grid)") for r in rows):
        md += ["", "Rows marked (quick grid) come from `eval.py --quick` (small grids, one or two trials per cell): "
                   "a check of the pipeline, not compared with the paper."]
    md += imitation_section(all_results)
    md += walk_section(all_results)
    md_path = out_dir / "table1.md"
    md_path.write_text("\n".join(md) + "\n")
    return md_path, csv_path


def imitation_section(all_results: dict) -> list[str]:
    """Markdown lines of the imitation metrics (joints demo) at every speed, for the policies that ran it."""
    rows = [(label, res["joints"]) for label, res in all_results.items() if "joints" in res]
    if not rows:
        return []
    out = ["", "Imitation (joints demo, flat ground; RMSE in deg of the phase-binned mean gait, mean of both legs; "
               "step = every step against the reference at its phase; torso pitch + = leaning back):", "",
           "| Policy | speed (m/s) | hip / knee / ankle vs reference | vs gait data | step RMSE vs reference | "
           "torso pitch mean abs / mean / peak abs | steps |", "|---|---:|---:|---:|---:|---:|---:|"]
    for label, res in rows:
        sc = res["scalars"]
        for v in res["arrays"]["speed_mps"]:
            key = imitation.speed_key(v)
            trio = lambda what: " / ".join(_fmt(sc.get(f"{what}_{k}_rmse_deg_{key}", math.nan), key="_deg")
                                           for k in M.LEG_JOINT_KINDS)
            pitch = " / ".join(_fmt(sc.get(f"torso_pitch_{k}_deg_{key}", math.nan), key="_deg")
                               for k in ("mean_abs", "mean", "peak_abs"))
            out.append(f"| {label} | {float(v):g} | {trio('ref')} | {trio('data')} | {trio('step')} | {pitch} | "
                       f"{sc.get(f'imitation_steps_{key}', '')} |")
    return out


def walk_section(all_results: dict) -> list[str]:
    """Markdown lines of the walk acceptance test (``demos._walk``) for the policies that ran it."""
    rows = [(label, res["walk"]["scalars"]) for label, res in all_results.items() if "walk" in res]
    if not rows:
        return []
    s0 = rows[0][1]
    lim = imitation.CRITERION
    out = ["", f"Walk test (flat, 0.4-1.6 m/s, 10 m without falling): task = success >= "
               f"{s0['walk_min_success']:.0%} and mean |v - v*| <= {s0['walk_max_speed_error_mps']} m/s; "
               f"imitation (configurations trained with the full imitation reward) = at "
               f"{imitation.HEADLINE_SPEED_MPS:g} m/s hip / knee / ankle RMSE vs the reference <= {lim['hip']:g} / "
               f"{lim['knee']:g} / {lim['ankle']:g} deg and mean |torso pitch| <= {lim['torso_pitch_mean_abs']:g} "
               f"deg; pass = task and, where it applies, imitation.", "",
           "| Policy | reached 10 m | mean abs(v - v*) (m/s) | task | hip / knee / ankle RMSE (deg) | "
           "mean abs torso pitch (deg) | imitation | pass |", "|---|---:|---:|---|---:|---:|---|---|"]
    for label, s in rows:
        task = s.get("walk_task_pass", s["walk_pass"])
        im = " / ".join(_fmt(s.get(f"walk_imitation_{k}", math.nan), key="_deg") for k in M.LEG_JOINT_KINDS)
        if "walk_imitation_applies" not in s:
            verdict = "not measured"
        elif not s["walk_imitation_applies"]:
            verdict = ("pass" if s["walk_imitation_pass"] else "over the limits") + " (not required)"
        else:
            verdict = "PASS" if s["walk_imitation_pass"] else f"FAIL ({s['walk_imitation_failed']})"
        out.append(f"| {label} | {s['walk_success']:.3f} | {_fmt(s['walk_mean_abs_speed_error_mps'])} | "
                   f"{'PASS' if task else 'FAIL'} | {im} | {_fmt(s.get('walk_imitation_torso_pitch_mean_abs', math.nan), key='_deg')} "
                   f"| {verdict} | {'PASS' if s['walk_pass'] else 'FAIL'} |")
    return out


# ------------------------------------------------------------------------------------------ figures
def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _groups(all_results, demo):
    """{name: [results of its policies having ``demo``]}: ``seed_groups``, or the label alone for a single
    policy."""
    if len(all_results) == 1:
        return {label: [res] for label, res in all_results.items() if demo in res}
    return {name: [res for _, res in members] for name, members in seed_groups(all_results, demo).items()}


def _label(group, members):
    return group if len(members) == 1 else f"{group} (mean +- SD, {len(members)} seeds)"


def _finish_single(fig, ax, path, xlabel, ylabel, title):
    """Label the one axis, add legend and grid, save the figure and close it."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    _save(fig, path)


def _save(fig, path, dpi=120):
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    _plt().close(fig)


def fig_velocity(all_results, path):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 5))
    vmax = 0.0
    for group, members in _groups(all_results, "velocity").items():
        a = [m["velocity"]["arrays"] for m in members]
        cmd = a[0]["speed_cmd_mps"]
        vmax = max(vmax, float(cmd.max()))
        if len(a) == 1:
            mean, sd = a[0]["speed_realised_mps"], a[0]["speed_sd_mps"]
        else:
            stack = np.stack([x["speed_realised_mps"] for x in a])
            mean, sd = np.nanmean(stack, 0), np.nanstd(stack, 0)
        line, = ax.plot(cmd, mean, "o-", ms=3, label=_label(group, members))
        ax.fill_between(cmd, mean - sd, mean + sd, color=line.get_color(), alpha=0.2)
    xs = np.linspace(0, max(vmax, 0.1) * 1.05, 50)
    ax.plot(xs, xs, "k--", lw=1, label="y = x")
    ax.fill_between(xs, xs * (1 - M.SPEED_BAND), xs * (1 + M.SPEED_BAND), color="gray", alpha=0.15,
                    label="+-10 %")
    _finish_single(fig, ax, path, "commanded speed (m/s)", "realised speed (m/s)",
                   "Velocity comparison (flat ground; fallen trials excluded)")


def fig_rotation(all_results, path):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for group, members in _groups(all_results, "rotation").items():
        a = [m["rotation"]["arrays"] for m in members]
        stack = np.stack([x["success_vs_angle"] for x in a])
        mean = stack.mean(0)
        line, = ax.plot(a[0]["ramp_deg"], mean, "o-", ms=3, label=_label(group, members))
        if len(a) > 1:
            ax.fill_between(a[0]["ramp_deg"], mean - stack.std(0), mean + stack.std(0), color=line.get_color(),
                            alpha=0.2)
    ax.axvspan(-5, 5, color="green", alpha=0.07, label="training ramps (+-5 deg)")
    ax.set_ylim(-0.05, 1.05)
    _finish_single(fig, ax, path, "ramp angle (deg, + = uphill)", "success rate (over speeds and trials)",
                   "Rotation demo")


def fig_noisy_range(all_results, plane, path):
    plt = _plt()
    groups = _groups(all_results, "noisy")
    if not groups:
        return
    first = next(iter(groups.values()))[0]["noisy"]["arrays"]
    res = first["resolution_m"]
    fig, axes = plt.subplots(1, len(res) + 1, figsize=(3.2 * (len(res) + 1), 3.6), sharey=True, squeeze=False)
    axes = axes[0]
    for group, members in groups.items():
        a = [m["noisy"]["arrays"] for m in members]
        amp_cm = 100 * a[0]["amplitude_m"]
        avg = np.stack([x[f"range_vs_amplitude_{plane}"] for x in a])
        line, = axes[0].plot(amp_cm, avg.mean(0), "o-", ms=3, label=_label(group, members))
        if len(a) > 1:
            axes[0].fill_between(amp_cm, avg.mean(0) - avg.std(0), avg.mean(0) + avg.std(0),
                                 color=line.get_color(), alpha=0.2)
        per = np.stack([x[f"range_vs_amplitude_resolution_{plane}"] for x in a])    # [S, gamma, amp]
        for j in range(len(res)):
            axes[j + 1].plot(amp_cm, per[:, j].mean(0), "o-", ms=2, color=line.get_color())
    axes[0].set_title(f"{plane}: average over resolutions")
    for j, g in enumerate(res):
        axes[j + 1].set_title(f"gamma = {g:g} m")
    for ax in axes:
        ax.set_xlabel("noise amplitude (cm)")
        ax.grid(alpha=0.3)
        ax.set_ylim(0, M.RANGE_CAP_M * 1.05)
    axes[0].set_ylabel(f"average max range (m, capped at {M.RANGE_CAP_M:g})")
    axes[0].legend(fontsize=6)
    fig.suptitle(f"Noisy plane {plane}: average maximum range before failure")
    _save(fig, path, dpi=110)


def fig_noisy_speed(all_results, path):
    """Noisy-plane success against the commanded speed, one panel per plane, from the per-trial successes
    (stored results of any date have them). Shaded: commands too slow to cover the goal within the time limit,
    where only a policy walking faster than commanded can succeed."""
    plt = _plt()
    groups = _groups(all_results, "noisy")
    if not groups:
        return
    first = next(iter(groups.values()))[0]["noisy"]["arrays"]
    planes = [str(p) for p in first["planes"]]
    slowest = M.GOAL_M / M.TIME_LIMIT_S
    fig, axes = plt.subplots(1, len(planes), figsize=(5.2 * len(planes), 3.8), sharey=True, squeeze=False)
    for group, members in groups.items():
        a = [m["noisy"]["arrays"] for m in members]
        speed = a[0]["speed_mps"]
        per = np.stack([x["trial_success"].mean(axis=(1, 2, 4)) for x in a])     # [S, plane, speed]
        mean, sd = per.mean(0), per.std(0)
        for i, ax in enumerate(axes[0]):
            line, = ax.plot(speed, mean[i], "o-", ms=3, label=_label(group, members))
            if len(a) > 1:
                ax.fill_between(speed, mean[i] - sd[i], mean[i] + sd[i], color=line.get_color(), alpha=0.2)
    for ax, plane in zip(axes[0], planes):
        ax.axvspan(0, slowest, color="gray", alpha=0.15,
                   label=f"command < {slowest:g} m/s: {M.GOAL_M:g} m not reachable in {M.TIME_LIMIT_S:g} s")
        ax.set_xlim(0, None)
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(f"{plane}: success over resolutions, amplitudes and trials")
        ax.set_xlabel("commanded speed (m/s)")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success rate")
    axes[0][0].legend(fontsize=6)
    _save(fig, path, dpi=110)


def fig_noisy_planes(path, amplitude_m=0.10):
    from mjx_biped import terrain as T
    plt = _plt()
    fig, axes = plt.subplots(1, len(T.REALISATIONS), figsize=(11, 3.2), sharey=True)
    for ax, (name, seed) in zip(np.atleast_1d(axes), T.REALISATIONS.items()):
        for g in T.RESOLUTIONS_M:
            ax.plot(T.GRID_X_M, 100 * T.noisy_plane_profile(seed, g, amplitude_m), lw=1, label=f"gamma {g:g} m")
        ax.set_xlim(-1, 15)
        ax.set_title(f"{name} (amplitude {100 * amplitude_m:g} cm)")
        ax.set_xlabel("x (m)")
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("height (cm)")
    np.atleast_1d(axes)[0].legend(fontsize=7)
    _save(fig, path, dpi=110)


def fig_tracking(all_results, path):
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    drew_cmd = False
    for label, res in all_results.items():
        if "tracking" not in res:
            continue
        a = res["tracking"]["arrays"]
        t = a["time_s"]
        if not drew_cmd:
            ax.plot(t, a["speed_cmd_mps"][0], "k--", lw=1.2, label="desired")
            drew_cmd = True
        v = a["speed_actual_mps"].copy()
        for i, f in enumerate(a["fall_step"]):
            v[i, int(f):] = np.nan
            if f < len(t):
                ax.axvline(t[int(f)], color="r", lw=0.8, alpha=0.5)
        ax.plot(t, np.nanmean(v, 0) if v.shape[0] > 1 else v[0], lw=1.2,
                label=f"{label} (actual, 1 s moving average)")
    _finish_single(fig, ax, path, "time (s)", "forward speed (m/s)", "Velocity tracking (red lines: falls)")


def fig_joints(all_results, path):
    """Joint angles vs the reference's phase: one row per commanded speed of the joints demo, one column per
    joint; the gait data (mean +- SD of the corpus cycles closest in speed), the generator's reference and each
    policy (mean +- SD over its trials' cycles, or over seeds), with the imitation RMSEs in the titles."""
    from mjx_biped import model as model_lib
    plt = _plt()
    groups = _groups(all_results, "joints")
    if not groups:
        return
    first = next(iter(groups.values()))[0]["joints"]["arrays"]
    speeds, ph = first["speed_mps"], first["phase"]
    names = model_lib.JOINT_NAMES
    fig, axes = plt.subplots(len(speeds), 7, figsize=(21, 3.1 * len(speeds)), squeeze=False)
    for i, v in enumerate(speeds):
        for j in range(7):
            ax = axes[i, j]
            if j >= 1:
                k = j - 1
                d, dsd = np.degrees(first["data_mean_rad"][i, :, k]), np.degrees(first["data_sd_rad"][i, :, k])
                ax.plot(ph, d, "k-", lw=1.5, label=f"gait data (mean of {imitation.DATA_CYCLES} cycles)")
                ax.fill_between(ph, d - dsd, d + dsd, color="k", alpha=0.12)
                ax.plot(ph, np.degrees(first["q_ref_rad"][i, :, k]), "k:", lw=1.4, label="generator reference")
            for group, members in groups.items():
                a = [m["joints"]["arrays"] for m in members]
                stack = np.stack([x["q_mean_rad"][i, :, j] for x in a])
                mean = stack[0] if len(a) == 1 else np.nanmean(stack, 0)
                sd = a[0]["q_sd_rad"][i, :, j] if len(a) == 1 else np.nanstd(stack, 0)
                line, = ax.plot(ph, np.degrees(mean), lw=1.2, label=_label(group, members))
                ax.fill_between(ph, np.degrees(mean - sd), np.degrees(mean + sd), color=line.get_color(), alpha=0.2)
            title = f"{names[j]}, {v:g} m/s"
            if len(groups) == 1:
                sc = next(iter(groups.values()))[0]["joints"]["scalars"]
                key = imitation.speed_key(v)
                if j == 0:
                    title += f"\nmean |pitch| {sc.get(f'torso_pitch_mean_abs_deg_{key}', np.nan):.1f} deg"
                else:
                    kind = M.LEG_JOINT_KINDS[(j - 1) % 3]
                    title += f"\nRMSE {kind} (both legs) {sc.get(f'ref_{kind}_rmse_deg_{key}', np.nan):.1f} deg"
            ax.set_title(title, fontsize=8)
            ax.grid(alpha=0.3)
            if i == len(speeds) - 1:
                ax.set_xlabel("reference phase (cycles)")
        axes[i, 0].set_ylabel("angle (deg, robot convention)")
    handles, labels = axes[0, 1].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc="lower center", ncol=min(len(labels), 6))
    fig.suptitle("Joint trajectories on flat ground after the warm-up; phase 0 = right foot strike of the reference")
    fig.tight_layout(rect=(0, 0.05, 1, 0.96))
    fig.savefig(path, dpi=90)
    plt.close(fig)


def fig_walk(all_results, path):
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.5))
    for group, members in _groups(all_results, "walk").items():
        arrs = [m["walk"]["arrays"] for m in members]
        cmd = arrs[0]["speed_cmd_mps"]
        succ = np.mean([x["success_vs_speed"] for x in arrs], axis=0)
        with warnings.catch_warnings():                   # speeds no trial reached 10 m at: NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            real = np.nanmean(np.stack([np.where(x["n_reached"] > 0, x["speed_realised_mps"], np.nan)
                                        for x in arrs]), axis=0)
        a1.plot(cmd, succ, "o-", ms=3, label=_label(group, members))
        a2.plot(cmd, real, "o-", ms=3, label=_label(group, members))
    a1.axhline(members[0]["walk"]["scalars"]["walk_min_success"], color="k", ls="--", lw=1, label="target")
    xs = np.linspace(0.35, 1.65, 10)
    a2.plot(xs, xs, "k--", lw=1, label="y = x")
    a1.set(xlabel="commanded speed (m/s)", ylabel="fraction of trials reaching 10 m", ylim=(-0.05, 1.05),
           title="Walk test: reach 10 m without falling")
    a2.set(xlabel="commanded speed (m/s)", ylabel="mean speed to 10 m (m/s)",
           title="Walk test: speed (successful trials)")
    for ax in (a1, a2):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    _save(fig, path)


def write_figures(all_results: dict, out_dir) -> list[Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    made = []
    have = lambda d: any(d in r for r in all_results.values())
    jobs = [("velocity", "velocity.png", fig_velocity), ("rotation", "rotation.png", fig_rotation),
            ("tracking", "tracking.png", fig_tracking), ("joints", "joints.png", fig_joints),
            ("walk", "walk.png", fig_walk)]
    for demo, name, fn in jobs:
        if have(demo):
            fn(all_results, out_dir / name)
            made.append(out_dir / name)
    if have("noisy"):
        for plane in ("NP0", "NP1"):
            fig_noisy_range(all_results, plane, out_dir / f"noisy_range_{plane}.png")
            made.append(out_dir / f"noisy_range_{plane}.png")
        fig_noisy_speed(all_results, out_dir / "noisy_speed.png")
        made.append(out_dir / "noisy_speed.png")
        fig_noisy_planes(out_dir / "noisy_planes.png")
        made.append(out_dir / "noisy_planes.png")
    return made
