"""Run directory: config + provenance (``run.json``), metrics CSV, TensorBoard events, progress line.

Layout of a run directory::
    run.json           full TrainConfig, seed, package versions, devices, git commit, command line, time
    config.json        the TrainConfig alone (what --resume reads)
    metrics.csv        one row per update (appended on resume)
    tb/                TensorBoard event files (tensorboardX)
    checkpoints/<update>/   orbax checkpoints (trainer)
    summary.json       total wall time and time to the end of the first update (compile included)
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from mjx_biped import provenance

# Columns always present, in order; other metrics follow in sorted order.
FIRST = ("update", "env_steps", "wall_s", "steps_per_s", "episode/reward", "episode/length",
         "episode/speed_error_mps", "learning_rate", "entropy_coef", "progress")


def fmt_duration(s: float) -> str:
    """Seconds as H:MM:SS ("?" when not finite)."""
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def write_config(run_dir: Path, cfg) -> None:
    run_dir.mkdir(parents=True, exist_ok=True)
    tmp = run_dir / "config.json.tmp"
    tmp.write_text(json.dumps(cfg.to_dict(), indent=2))
    tmp.replace(run_dir / "config.json")


def read_config(run_dir) -> dict:
    path = Path(run_dir) / "config.json"
    if not path.exists():
        raise FileNotFoundError(f"{path} does not exist: {run_dir} is not a run directory of train.py")
    return json.loads(path.read_text())


def _speed_error_key(row: dict) -> str | None:
    for k in row:
        if k.startswith("episode/") and "speed_err" in k:
            return k
    return None


def progress_line(row: dict, last_update: int, samples_per_update: int, eta_s: float) -> str:

    total = last_update * samples_per_update

    def f(k, spec=".3g"):
        v = row.get(k)
        return "n/a" if v is None or (isinstance(v, float) and math.isnan(v)) else format(v, spec)

    sk = _speed_error_key(row)
    sps = row["steps_per_s"]
    return (f"update {row['update']}/{last_update} | steps {row['env_steps'] / 1e6:.2f}M/{total / 1e6:.2f}M | "
            f"{'n/a' if math.isnan(sps) else f'{sps:,.0f}'} steps/s | ETA {fmt_duration(eta_s)} | "
            f"ep reward {f('episode/reward', '.1f')} | speed err {f(sk, '.3f') if sk else 'n/a'} m/s | "
            f"ep len {f('episode/length', '.0f')} | lr {f('learning_rate', '.2e')} | "
            f"kl {f('approx_kl', '.4f')} | wall {fmt_duration(row['wall_s'])}")


class RunLogger:
    def __init__(self, run_dir, cfg, *, resume: bool = False, resume_update: int | None = None, log=print):
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if not resume:
            write_config(self.run_dir, cfg)
        provenance.write_run_info(self.run_dir / ("run_resumed.json" if resume else "run.json"),
                                  cfg.to_dict(), seed=cfg.seed)
        self.csv_path = self.run_dir / "metrics.csv"
        self._fields = None
        if resume and self.csv_path.exists():
            lines = self.csv_path.read_text().splitlines()
            header = lines[0].strip() if lines else ""
            self._fields = header.split(",") if header else None
            if resume_update is not None and lines:
                # rows written after the checkpoint we resume from are dropped (they will be redone)
                keep = [lines[0]] + [l for l in lines[1:] if l and int(l.split(",")[0]) <= resume_update]
                tmp = self.csv_path.with_suffix(".csv.tmp")
                tmp.write_text("\n".join(keep) + "\n")
                tmp.replace(self.csv_path)
        self._fh = None
        try:
            from tensorboardX import FileWriter
            from tensorboardX.proto.summary_pb2 import Summary
            self.tb, self._summary = FileWriter(str(self.run_dir / "tb")), Summary
        except ImportError:  # pragma: no cover - tensorboardX is a pinned dependency
            log("tensorboardX is not installed: no TensorBoard events")
            self.tb = None

    def write(self, row: dict) -> None:
        if self._fields is None:
            rest = sorted(k for k in row if k not in FIRST)
            self._fields = [k for k in FIRST if k in row] + rest
            self._fh = self.csv_path.open("w", newline="")
            csv.writer(self._fh).writerow(self._fields)
        if self._fh is None:
            self._fh = self.csv_path.open("a", newline="")
        csv.writer(self._fh).writerow([row.get(k, "") for k in self._fields])
        self._fh.flush()
        if self.tb is not None:
            # one Summary event per row holding every scalar, not one event per scalar: the same curves for
            # much less host time, which runs once per update and member between device calls
            values = [self._summary.Value(tag=k, simple_value=float(v)) for k, v in row.items()
                      if k not in ("update", "env_steps") and isinstance(v, (int, float)) and math.isfinite(v)]
            self.tb.add_summary(self._summary(value=values), int(row["env_steps"]))
            self.tb.flush()

    def close(self, **summary) -> None:
        if self._fh is not None:
            self._fh.close()
        if self.tb is not None:
            self.tb.close()
        path = self.run_dir / "summary.json"
        old = json.loads(path.read_text()) if path.exists() else {}
        segments = old.get("segments", []) + [summary]
        path.write_text(json.dumps({"segments": segments}, indent=2))
