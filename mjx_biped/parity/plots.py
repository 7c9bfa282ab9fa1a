"""PNG plots of a scenario: the compared quantities of every simulator over time, their differences from the
reference simulator, and the feet's loaded intervals."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mjx_biped.parity import compare  # noqa: E402

_COLORS = {"mujoco": "tab:blue", "mjx": "tab:green", "bullet": "tab:red"}


def plot_scenario(m, trajs: list, title: str, path) -> Path:
    """``trajs[0]`` is the reference. Panels: each quantity (top rows), |difference| to the reference on a
    log scale, and per-foot loaded state (force >= 10 N)."""
    ref = trajs[0]
    qty = compare.quantities(m)
    names = list(qty)
    ncol = 3
    nrow = int(np.ceil(len(names) / ncol)) + 2
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 2.4 * nrow), squeeze=False)
    for k, name in enumerate(names):
        ax = axes[k // ncol, k % ncol]
        i, unit = qty[name]
        for tr in trajs:
            ax.plot(tr.time_s, tr.qpos[:, i], color=_COLORS.get(tr.sim), lw=1.2, label=tr.sim)
        ax.set_title(name, fontsize=9)
        ax.set_ylabel(unit, fontsize=8)
        ax.tick_params(labelsize=7)
    for k in range(len(names), (nrow - 2) * ncol):
        axes[k // ncol, k % ncol].axis("off")
    axes[0, 0].legend(fontsize=7)
    # differences
    row = nrow - 2
    groups = {"positions (m)": [n for n in names if n.endswith("_m")],
              "torso pitch (rad)": [n for n in names if n == "pitch_rad"],
              "max leg joint (rad)": ["joints_max_rad"]}
    for c, (label, keys) in enumerate(groups.items()):
        ax = axes[row, c]
        for tr in trajs[1:]:
            div = compare.divergence(m, ref, tr)
            for key in keys:
                ax.semilogy(tr.time_s[:div[key].size], np.maximum(div[key], 1e-12), color=_COLORS.get(tr.sim),
                            ls="-" if "height" in key or key in ("pitch_rad", "joints_max_rad") else "--",
                            lw=1, label=f"{tr.sim} {key}")
        ax.set_title(f"|{label} - {ref.sim}|", fontsize=9)
        ax.tick_params(labelsize=7)
        if keys and len(trajs) > 1:
            ax.legend(fontsize=6)
        if not keys:
            ax.axis("off")
    # contact
    for side, foot in enumerate(("right", "left")):
        ax = axes[nrow - 1, side]
        for k, tr in enumerate(trajs):
            loaded = tr.foot_force_n[:, side] >= compare.LOADED_THRESHOLD_N
            ax.fill_between(tr.time_s, k, k + 0.8 * loaded, step="post", color=_COLORS.get(tr.sim), alpha=0.7)
        ax.set_yticks(np.arange(len(trajs)) + 0.4, [tr.sim for tr in trajs], fontsize=7)
        ax.set_title(f"{foot} foot loaded (>= {compare.LOADED_THRESHOLD_N:g} N)", fontsize=9)
        ax.tick_params(labelsize=7)
    ax = axes[nrow - 1, 2]
    for tr in trajs:
        ax.plot(tr.time_s, tr.foot_force_n.sum(1), color=_COLORS.get(tr.sim), lw=1, label=tr.sim)
    ax.set_title("total foot normal force (N)", fontsize=9)
    ax.tick_params(labelsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)", fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_noisy_transfer(results: dict, path) -> Path:
    """Noisy-plane transfer (``transfer.noisy_transfer_grid`` rows per policy label): success and mean range
    against the amplitude, MJX solid and PyBullet dashed, one colour per policy (means over the planes,
    resolutions, speeds and trials; amplitude 0 is the flat control)."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for k, (label, rows) in enumerate(results.items()):
        colour = f"C{k}"
        for sim, style in (("mjx", "-"), ("bullet", "--")):
            rs = [r for r in rows if r["sim"] == sim]
            amps = sorted({r["amplitude_m"] for r in rs})
            for ax, key in zip(axes, ("success", "range_m")):
                y = [np.mean([r[key] for r in rs if r["amplitude_m"] == a]) for a in amps]
                ax.plot(100 * np.asarray(amps), y, style, marker="o", color=colour,
                        label=f"{label}, {'MJX' if sim == 'mjx' else 'PyBullet'}")
    axes[0].set(xlabel="noise amplitude (cm)", ylabel="success (10 m within 20 s)", ylim=(-0.05, 1.05))
    axes[1].set(xlabel="noise amplitude (cm)", ylabel="mean range (m, capped at 10)", ylim=(0, 10.5))
    axes[0].legend(fontsize=7)
    fig.suptitle("Noisy planes: MJX (solid) vs PyBullet height field (dashed)")
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
