"""Training curves (PNG) from a run's ``metrics.csv``.

    python -m mjx_biped.ppo.curves RUN_DIR [--out RUN_DIR/training_curve.png]
    python -m mjx_biped.ppo.curves RUN_A RUN_B ... --labels A B ... --out compare.png [--x update] [--imitation]

One run: panels against environment steps of episode reward, episode length (control steps), speed error
(m/s), and the per-step reward terms ``step/reward/<term>``, each with the sign it enters the reward with
(``rewards.SIGN_IN_REWARD``: the torque penalty drawn negative). Several runs: the first three panels with one
line per run (``plot_comparison``), against environment steps or PPO updates (``--x update``);
``--imitation`` adds the per-step hip / knee / ankle position-imitation terms and the policy's entropy.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np

from mjx_biped.env.rewards import SIGN_IN_REWARD

PANELS = (("episode/reward", "episode reward"), ("episode/length", "episode length (10 ms steps)"),
          ("episode/speed_error_mps", "speed error |v - v*| (m/s)"))
IMITATION_PANELS = (("step/reward/imitation_hip_pos", "hip position imitation term / step (max 0.75)"),
                    ("step/reward/imitation_knee_pos", "knee position imitation term / step (max 0.75)"),
                    ("step/reward/imitation_ankle_pos", "ankle position imitation term / step (max 0.25)"),
                    ("entropy", "policy entropy (nats)"))
# legend names that say what a logged term holds beyond its name
TERM_LABELS = {"torque": "-torque (penalty)",
               "alive": "alive (with the paper preset: includes the termination reward)"}
X_AXES = {"env_steps": ("env_steps", 1e-6, "environment steps (millions)"), "update": ("update", 1.0, "PPO updates")}


def read_metrics(run_dir) -> dict[str, np.ndarray]:
    path = Path(run_dir) / "metrics.csv"
    if not path.is_file():
        raise FileNotFoundError(f"{str(path)!r} does not exist (expected a training run directory)")
    with path.open() as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{str(path)!r} has no rows")
    return {k: np.array([float(r[k]) if r[k] not in ("", None) else np.nan for r in rows]) for k in rows[0]}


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


def plot_comparison(run_dirs, labels, out, title=None, x="env_steps", panels=PANELS) -> Path:
    """``panels`` ((metrics.csv column, label), ...) of several runs against ``x`` (a key of ``X_AXES``), one
    line per run; three panels a row."""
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
        for ax, (key, _) in zip(axes, panels):
            if key in m:
                ax.plot(m[column] * scale, m[key], lw=1.2, label=label)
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
    p.add_argument("--labels", nargs="+", help="one per run (several runs; default: the directory names)")
    p.add_argument("--out", type=Path, help="required with several runs")
    p.add_argument("--title")
    p.add_argument("--x", default="env_steps", choices=sorted(X_AXES), help="several runs: the x axis")
    p.add_argument("--imitation", action="store_true", help="several runs: add the imitation terms and entropy")
    args = p.parse_args(argv)
    if len(args.run_dirs) == 1:
        print(f"wrote {plot_curves(args.run_dirs[0], args.out, args.title)}")
        return
    if args.out is None:
        p.error("--out is required when comparing several runs")
    labels = args.labels or [d.name for d in args.run_dirs]
    panels = PANELS + IMITATION_PANELS if args.imitation else PANELS
    print(f"wrote {plot_comparison(args.run_dirs, labels, args.out, args.title, args.x, panels)}")


if __name__ == "__main__":
    main()
