"""How many SGD epochs does a population program run per update, against what its members would run alone?

    python scripts/population_epochs.py RUN_DIR [RUN_DIR ...]

A run directory of ``train.py`` with several members (``RUN_DIR/<name>/seed<k>/metrics.csv[.gz]``). Per update
and member, the epochs that member computes before its KL early stop: ``floor(sgd_steps / n_minibatches) + 1``
once stopped (the stopping epoch runs to its end, its remaining steps as selects), all ``num_epochs`` if not. A
single run skips the epochs after its stop; a population's members step in lockstep, so it runs an epoch while any
member has not stopped: the maximum over its members. Prints the mean over updates of each member's own epochs and
of the maximum, and their ratio (the SGD work a population does beyond its average member, a cost a single run
does not pay). A diagnostic of the records, not a test; the member's ``config.json`` gives the epoch and
minibatch counts.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from mjx_biped.ppo import curves, runlog


def epochs_computed(sgd_steps, kl_stopped, n_minibatches: int, num_epochs: int) -> np.ndarray:
    """Epochs computed per update from the metrics' ``sgd_steps`` (SGD steps kept) and ``kl_stopped`` (0 / 1)."""
    sgd_steps, stopped = np.asarray(sgd_steps, float), np.asarray(kl_stopped, float) > 0.5
    return np.where(stopped, np.minimum(num_epochs, np.floor(sgd_steps / n_minibatches) + 1), num_epochs)


def _member_epochs(member_dir: Path) -> np.ndarray:
    """Epochs computed per update by one member, from its metrics and config.json."""
    m = curves.read_metrics(member_dir)
    if "sgd_steps" not in m or "kl_stopped" not in m:
        raise ValueError(f"{member_dir}: expected a metrics.csv with columns sgd_steps and kl_stopped")
    ppo = runlog.read_config(member_dir)["ppo"]
    n_minibatches = ppo["num_envs"] * ppo["unroll_length"] // ppo["minibatch_size"]
    return epochs_computed(m["sgd_steps"], m["kl_stopped"], n_minibatches, ppo["num_epochs"])


def population_epochs(run_dir: Path) -> dict:
    """Per member the mean epochs computed, and the mean over updates of their maximum (common updates only)."""
    files = sorted(list(run_dir.glob("*/seed*/metrics.csv")) + list(run_dir.glob("*/seed*/metrics.csv.gz")))
    if len(files) < 2:
        raise ValueError(f"{run_dir}: expected a population run directory (<name>/seed<k>/metrics.csv for 2 or "
                         f"more members), found {len(files)} member metrics file(s)")
    per_member = {f"{f.parent.parent.name}/{f.parent.name}": _member_epochs(f.parent) for f in files}
    n = min(len(e) for e in per_member.values())
    stacked = np.stack([e[:n] for e in per_member.values()])
    return {"updates": n, "own": {k: float(e[:n].mean()) for k, e in per_member.items()},
            "max": float(stacked.max(axis=0).mean()), "mean_own": float(stacked.mean())}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dirs", nargs="+", type=Path)
    args = ap.parse_args(argv)
    for d in args.run_dirs:
        r = population_epochs(d)
        own = ", ".join(f"{k} {v:.2f}" for k, v in r["own"].items())
        print(f"{d}: {len(r['own'])} members, {r['updates']} updates; epochs per update, own: {own}; "
              f"mean {r['mean_own']:.2f}; lockstep (max over members) {r['max']:.2f} = "
              f"{r['max'] / r['mean_own']:.2f} x the mean member's")
    return 0


if __name__ == "__main__":
    sys.exit(main())
