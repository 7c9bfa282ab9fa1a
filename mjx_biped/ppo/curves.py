"""Training curves (PNG) from a run's ``metrics.csv``.

    python -m mjx_biped.ppo.curves RUN_DIR [--out RUN_DIR/training_curve.png]
    python -m mjx_biped.ppo.curves RUN_A RUN_B ... --labels A B ... --out compare.png [--x update] [--imitation]
                                   [--smooth N]

One run: panels against environment steps of episode reward, episode length (control steps), speed error
(m/s), and the per-step reward terms ``step/reward/<term>``, each with the sign it enters the reward with
(``rewards.SIGN_IN_REWARD``: the torque penalty drawn negative). Several runs: the first three panels with one
line per run (``plot_comparison``), against environment steps or PPO updates (``--x update``);
``--imitation`` adds the per-step hip / knee / ankle position-imitation terms, each divided by the run's own
weight (``reward.imitation_pos_weights`` in its config.json) so that runs trained with different weights compare:
the quotient is the batch mean of the term's kernel exp(-k sqrt(e_right^2 + e_left^2)) (1 = on the reference),
and the torso pitch and the policy's entropy; it also prints each run's kernels averaged over its last 10 % of
updates. ``--smooth N`` draws the running mean over N logged updates. A run's metrics may be kept gzipped
(``metrics.csv.gz``).
"""

from __future__ import annotations

import argparse
import csv
import gzip
from pathlib import Path

import numpy as np

from mjx_biped.env.rewards import JOINT_KINDS, SIGN_IN_REWARD   # JOINT_KINDS: the order of imitation_pos_weights

PANELS = (("episode/reward", "episode reward"), ("episode/length", "episode length (10 ms steps)"),
          ("episode/speed_error_mps", "speed error |v - v*| (m/s)"))
IMITATION_PANELS = tuple((f"kernel/{j}", f"{j} position imitation term / its weight (1 = on the reference)")
                         for j in JOINT_KINDS) + (
    ("step/pitch_rad", "torso pitch, mean over steps (rad, + = leaning back)"), ("entropy", "policy entropy (nats)"))
# legend names that say what a logged term holds beyond its name
TERM_LABELS = {"torque": "-torque (penalty)",
               "alive": "alive (with the paper preset: includes the termination reward)"}
X_AXES = {"env_steps": ("env_steps", 1e-6, "environment steps (millions)"), "update": ("update", 1.0, "PPO updates")}


def read_metrics(run_dir) -> dict[str, np.ndarray]:
    """A run's ``metrics.csv`` (or ``metrics.csv.gz``) as columns; empty cells read as NaN."""
    path = Path(run_dir) / "metrics.csv"
    if not path.is_file() and path.with_suffix(".csv.gz").is_file():
        path = path.with_suffix(".csv.gz")
    if not path.is_file():
        raise FileNotFoundError(f"{str(path)!r} does not exist (expected a training run directory)")
    with (gzip.open(path, "rt") if path.suffix == ".gz" else path.open()) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{str(path)!r} has no rows")
    return {k: np.array([float(r[k]) if r[k] not in ("", None) else np.nan for r in rows]) for k in rows[0]}


def imitation_pos_weights(run_dir) -> tuple[float, ...]:
    """The run's hip, knee and ankle position-imitation weights, from its config.json (the environment's
    defaults under the run's overrides)."""
    from mjx_biped.ppo import configs, population, runlog
    cfg = configs.TrainConfig.from_dict(runlog.read_config(run_dir))
    reward = getattr(population.env_config(cfg), "reward", None)
    if reward is None or not hasattr(reward, "imitation_pos_weights"):
        raise ValueError(f"{str(run_dir)!r}: environment {cfg.env!r} has no reward.imitation_pos_weights")
    return tuple(float(w) for w in reward.imitation_pos_weights)


def add_kernels(m: dict, run_dir) -> dict:
    """``m`` with ``kernel/<joint>`` columns: the position-imitation term per step over the run's weight."""
    weights = imitation_pos_weights(run_dir)
    out = dict(m)
    for j, w in zip(JOINT_KINDS, weights):
        key = f"step/reward/imitation_{j}_pos"
        if key in m and w > 0:
            out[f"kernel/{j}"] = m[key] / w
    return out


def tail_means(m: dict, keys, fraction=0.1) -> dict:
    """The mean of each column over the last ``fraction`` of the logged updates (NaN cells left out)."""
    n = len(m["update"])
    start = min(int(n * (1.0 - fraction)), n - 1)
    return {k: float(np.nanmean(m[k][start:])) for k in keys if k in m}


def default_labels(run_dirs) -> list[str]:
    """The shortest trailing parts of the run directories' paths that tell them apart (``seed0`` for one run,
    ``aw05/seed0`` and ``hk125/seed0`` for the same seed of two variants)."""
    parts = [Path(d).resolve().parts for d in run_dirs]
    for n in range(1, max(len(q) for q in parts) + 1):
        labels = ["/".join(q[-n:]) for q in parts]
        if len(set(labels)) == len(labels):
            return labels
    return labels


def running_mean(y: np.ndarray, n: int) -> np.ndarray:
    """The mean over the last ``n`` values at each point (fewer at the start); NaNs left out."""
    if n <= 1:
        return y
    valid = np.isfinite(y)
    csum = np.concatenate([[0.0], np.cumsum(np.where(valid, y, 0.0))])
    ccount = np.concatenate([[0], np.cumsum(valid)])
    hi = np.arange(1, len(y) + 1)
    lo = np.maximum(hi - n, 0)
    count = ccount[hi] - ccount[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, (csum[hi] - csum[lo]) / count, np.nan)


def plot_curves(run_dir, out=None, title=None) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    m = read_metrics(run_dir)
    x = m["env_steps"] / 1e6
    fig, axes = plt.subplots(1, len(PANELS) + 1, figsize=(4.2 * (len(PANELS) + 1), 3.6))
    for ax, (key, label) in zip(axes, PANELS):
        if key in m:
            ax.plot(x, m[key], lw=1.2)
        ax.set_ylabel(label)
    terms = sorted(k for k in m if k.startswith("step/reward/"))
    for k in terms:
        name = k.removeprefix("step/reward/")
        sign = SIGN_IN_REWARD.get(name, 1.0)
        axes[-1].plot(x, sign * m[k], lw=1.0, label=TERM_LABELS.get(name, name))
    axes[-1].set_ylabel("reward term per step, signed as it enters the reward")
    if terms:
        axes[-1].legend(fontsize=6, ncol=2)
    for ax in axes:
        ax.set_xlabel("environment steps (millions)")
        ax.grid(alpha=0.3)
    fig.suptitle(title or f"training curve: {Path(run_dir).name}", fontsize=10)
    return _save(fig, Path(out) if out else Path(run_dir) / "training_curve.png")


def _save(fig, out: Path) -> Path:
    import matplotlib.pyplot as plt
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def plot_comparison(run_dirs, labels, out, title=None, x="env_steps", panels=PANELS, smooth=1) -> Path:
    """``panels`` ((metrics.csv column or ``kernel/<joint>``, label), ...) of several runs against ``x`` (a key of
    ``X_AXES``), one line per run, each the running mean over ``smooth`` logged updates; three panels a row."""
    if len(labels) != len(run_dirs):
        raise ValueError(f"{len(labels)} labels for {len(run_dirs)} runs: give one label per run")
    if x not in X_AXES:
        raise ValueError(f"x={x!r}: expected one of {sorted(X_AXES)}")
    column, scale, xlabel = X_AXES[x]
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ncol = min(3, len(panels))
    nrow = -(-len(panels) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.4 * ncol, 3.6 * nrow), squeeze=False)
    axes = axes.ravel()
    for run_dir, label in zip(run_dirs, labels):
        m = read_metrics(run_dir)
        if any(key.startswith("kernel/") for key, _ in panels):
            m = add_kernels(m, run_dir)
        for ax, (key, _) in zip(axes, panels):
            if key in m:
                ax.plot(m[column] * scale, running_mean(m[key], smooth), lw=1.2, label=label)
    for ax in axes[len(panels):]:
        ax.axis("off")
    for ax, (_, ylabel) in zip(axes, panels):
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel, fontsize=8)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, Path(out))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_dirs", type=Path, nargs="+")
    p.add_argument("--labels", nargs="+",
                   help="one per run (several runs; default: the shortest path endings that differ)")
    p.add_argument("--out", type=Path, help="required with several runs")
    p.add_argument("--title")
    p.add_argument("--x", default="env_steps", choices=sorted(X_AXES), help="several runs: the x axis")
    p.add_argument("--imitation", action="store_true",
                   help="several runs: add the position-imitation terms over their weights, and entropy")
    p.add_argument("--smooth", type=int, default=1, help="several runs: running mean over N logged updates")
    args = p.parse_args(argv)
    if len(args.run_dirs) == 1:
        print(f"wrote {plot_curves(args.run_dirs[0], args.out, args.title)}")
        return
    if args.out is None:
        p.error("--out is required when comparing several runs")
    labels = args.labels or default_labels(args.run_dirs)
    if args.smooth < 1:
        p.error(f"--smooth {args.smooth}: expected a number of updates >= 1")
    panels = PANELS + IMITATION_PANELS if args.imitation else PANELS
    print(f"wrote {plot_comparison(args.run_dirs, labels, args.out, args.title, args.x, panels, args.smooth)}")
    if args.imitation:
        keys = [f"kernel/{j}" for j in JOINT_KINDS] + ["step/pitch_rad", "episode/speed_error_mps"]
        print("last 10 % of updates: " + " | ".join(keys))
        for run_dir, label in zip(args.run_dirs, labels):
            means = tail_means(add_kernels(read_metrics(run_dir), run_dir), keys)
            print(f"{label}: " + " | ".join(f"{means.get(k, float('nan')):.3f}" for k in keys))


if __name__ == "__main__":
    main()
