"""The paper's generator grid search, vmapped over learning rates and seeds.

    python -m mjx_biped.gait.search --out DIR [--corpus FILE] [--quick] [--max-epochs N] [grid overrides]

Grid (the paper's): hidden layers {1, 2, 3} x widths {128, 256, 512} x Adam learning rate {1e-3, 1e-4, 1e-5}
x batch {32, 64, 128} x activation {ReLU, Tanh}, 5 seeds, up to 10 000 epochs with early stopping on the
validation subjects. Configurations of equal shape (layers, width, activation, batch) form a *group*: its
learning rates x seeds are trained together in one vmapped ``train_models`` call (training stops when no
model of the group improved for ``--patience-epochs``; each model keeps its own best parameters).

Subjects are split three ways as ``mjx_biped.gait.train`` does (``split_three_ways``, same fractions and
``--split-seed``): validation subjects rank the models (early stopping and ranking), test subjects are only
reported. Writes into ``--out``:

* ``results.csv``: one row per model: configuration, lr, seed, best epoch, epochs run, validation loss
  (the standardised training objective: angles + log period), validation and test RMSE (degrees, all joints
  and phase samples), test period RMS error (%), and the group's wall time (shared by its models);
* ``results.md``: configurations ranked by the mean over seeds of the validation loss (``--rank-by``), with
  mean +- SD over seeds;
* ``search.json`` (the settings results are comparable under) and ``run.json`` (config, versions, seed).

Resumable: groups whose rows are all in ``results.csv`` are skipped; a changed corpus, split or training
setting in the same ``--out`` is refused. ``--quick`` shrinks the grid for a smoke run.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import itertools
import json
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from mjx_biped.gait import reference
from mjx_biped.gait.cycles import GaitCorpus
from mjx_biped.gait.generator import GeneratorConfig, train_models
from mjx_biped.gait.train import DEFAULT_CORPUS, split_three_ways
from mjx_biped.provenance import write_run_info

PAPER_GRID = dict(hidden_layers=(1, 2, 3), width=(128, 256, 512), learning_rate=(1e-3, 1e-4, 1e-5),
                  batch_size=(32, 64, 128), activation=("relu", "tanh"), seeds=(0, 1, 2, 3, 4))
PAPER_MAX_EPOCHS = 10_000
QUICK_GRID = dict(hidden_layers=(1, 2), width=(128, 256), learning_rate=(1e-3, 1e-4), batch_size=(64,),
                  activation=("relu",), seeds=(0, 1))
QUICK_MAX_EPOCHS = 200
PAPER_BEST = dict(hidden_layers=2, width=512, activation="relu", batch_size=64, learning_rate=1e-4)

GROUP_KEYS = ("hidden_layers", "width", "activation", "batch_size")
CONFIG_KEYS = GROUP_KEYS + ("learning_rate",)
COLUMNS = CONFIG_KEYS + ("seed", "best_epoch", "epochs_run", "val_loss", "val_rmse_deg", "test_rmse_deg",
                         "test_period_rmse_pct", "group_wall_s", "n_models_in_group")
RANK_METRICS = ("val_loss", "val_rmse_deg")
# settings under which rows of one results.csv are comparable (checked on resume)
COMPARABLE = ("corpus_sha256", "split_seed", "test_fraction", "val_fraction", "max_epochs", "patience_epochs",
              "epochs_per_call")


# ----------------------------------------------------------------------------------------------------------
# CSV rows
# ----------------------------------------------------------------------------------------------------------

def _parse_row(row: dict) -> dict:
    out = dict(row)
    for k in ("hidden_layers", "width", "batch_size", "seed", "best_epoch", "epochs_run", "n_models_in_group"):
        out[k] = int(row[k])
    for k in ("learning_rate", "val_loss", "val_rmse_deg", "test_rmse_deg", "test_period_rmse_pct", "group_wall_s"):
        out[k] = float(row[k])
    return out


def read_results(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None:
            return []
        if tuple(reader.fieldnames) != COLUMNS:
            raise ValueError(f"{path} has columns {reader.fieldnames}, expected {list(COLUMNS)}; "
                             f"not a results file of this search (use another --out)")
        return [_parse_row(r) for r in reader]


def write_results(path: Path, rows: list[dict]) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(r[k]) if isinstance(r[k], float) else r[k]) for k in COLUMNS})
    tmp.replace(path)


def group_key(row: dict) -> tuple:
    return tuple(row[k] for k in GROUP_KEYS)


def completed_groups(rows: list[dict], learning_rates, seeds) -> set[tuple]:
    """Groups that hold a row for every (learning rate, seed) asked for."""
    need = {(float(lr), int(s)) for lr in learning_rates for s in seeds}
    have: dict[tuple, set] = {}
    for r in rows:
        have.setdefault(group_key(r), set()).add((r["learning_rate"], r["seed"]))
    return {g for g, got in have.items() if need <= got}


# ----------------------------------------------------------------------------------------------------------
# Ranking
# ----------------------------------------------------------------------------------------------------------

def _mean_sd(values):
    a = np.asarray(values, np.float64)
    return float(a.mean()), (float(a.std(ddof=1)) if len(a) > 1 else float("nan"))


def rank_configurations(rows: list[dict], rank_by: str = "val_loss") -> list[dict]:
    """Per configuration (layers, width, activation, batch, lr): mean and SD over seeds; sorted by the mean of
    ``rank_by`` (lowest first)."""
    if rank_by not in RANK_METRICS:
        raise ValueError(f"rank_by must be one of {RANK_METRICS}, got {rank_by!r}")
    by_config: dict[tuple, list[dict]] = {}
    for r in rows:
        by_config.setdefault(tuple(r[k] for k in CONFIG_KEYS), []).append(r)
    ranked = []
    for key, rs in by_config.items():
        entry = dict(zip(CONFIG_KEYS, key), n_seeds=len(rs), seeds=sorted(r["seed"] for r in rs))
        for m in ("val_loss", "val_rmse_deg", "test_rmse_deg", "test_period_rmse_pct", "best_epoch"):
            entry[m + "_mean"], entry[m + "_sd"] = _mean_sd([r[m] for r in rs])
        ranked.append(entry)
    ranked.sort(key=lambda e: (e[rank_by + "_mean"], e["val_loss_mean"]))
    for i, e in enumerate(ranked):
        e["rank"] = i + 1
    return ranked


def _pm(m, s, fmt="{:.4f}"):
    return fmt.format(m) + ("" if not math.isfinite(s) else " ± " + fmt.format(s))


def format_markdown(ranked: list[dict], info: dict, rank_by: str) -> str:
    synthetic = info.get("corpus_synthetic")
    lines = [f"# Gait generator grid search{' (synthetic-from-normative corpus)' if synthetic else ''}", "",
             f"- corpus: {info['corpus']} ({info['n_cycles']} cycles, {info['n_subjects']} subjects"
             f"{'; SYNTHETIC-FROM-NORMATIVE: cycles drawn, not measured' if synthetic else ''})",
             f"- subjects: train {info['n_train_subjects']}, validation {info['n_val_subjects']} (early stopping and "
             f"ranking), test {info['n_test_subjects']} (reported only); split seed {info['split_seed']}",
             f"- up to {info['max_epochs']} epochs, patience {info['patience_epochs']} epochs"
             f"{'; QUICK smoke grid, not the paper grid' if info.get('quick') else ''}",
             f"- ranked by the mean over seeds of {rank_by} (validation subjects); RMSE in degrees over all six "
             f"joints and 32 phase samples; mean ± SD over seeds",
             f"- {len(ranked)} configurations, {sum(e['n_seeds'] for e in ranked)} models", ""]
    best = [e for e in ranked if all(e[k] == v for k, v in PAPER_BEST.items())]
    if best:
        lines += [f"The paper's best configuration (2 x 512 ReLU, lr 1e-4, batch 64) ranks {best[0]['rank']} of "
                  f"{len(ranked)}.", ""]
    lines += ["| rank | layers | width | activation | batch | lr | seeds | val loss | val RMSE deg | test RMSE deg | "
              "test period RMS % | best epoch |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for e in ranked:
        lines.append(
            f"| {e['rank']} | {e['hidden_layers']} | {e['width']} | {e['activation']} | {e['batch_size']} | "
            f"{e['learning_rate']:g} | {e['n_seeds']} | {_pm(e['val_loss_mean'], e['val_loss_sd'])} | "
            f"{_pm(e['val_rmse_deg_mean'], e['val_rmse_deg_sd'], '{:.3f}')} | "
            f"{_pm(e['test_rmse_deg_mean'], e['test_rmse_deg_sd'], '{:.3f}')} | "
            f"{_pm(e['test_period_rmse_pct_mean'], e['test_period_rmse_pct_sd'], '{:.2f}')} | "
            f"{_pm(e['best_epoch_mean'], e['best_epoch_sd'], '{:.0f}')} |")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------------------------------
# The search
# ----------------------------------------------------------------------------------------------------------

def model_errors(config: GeneratorConfig, stats, params: list, corpora: list[GaitCorpus]) -> list[np.ndarray]:
    """Per corpus, ``[n_models, 2]`` = (RMSE deg over all joints and samples, period RMS error %) of each model.

    All models and corpora in one jitted, vmapped evaluation (one compilation per architecture)."""
    stacked = jax.tree.map(lambda *a: jnp.stack(a), *params)
    speed = jnp.asarray(np.concatenate([c.speed_mps for c in corpora]))
    legs = jnp.asarray(np.concatenate([c.leg_length_m for c in corpora]))

    @jax.jit
    def all_cycles(stacked_params):
        return jax.vmap(lambda p: reference.cycle(reference.Generator(p, stats, config), speed, legs))(stacked_params)

    cyc, period = (np.asarray(a, np.float64) for a in all_cycles(stacked))
    out, start = [], 0
    for c in corpora:
        sl = slice(start, start + len(c))
        start += len(c)
        rmse_deg = np.rad2deg(np.sqrt(np.mean((cyc[:, sl] - c.cycles_rad) ** 2, axis=(1, 2, 3))))
        period_pct = 100 * np.sqrt(np.mean((period[:, sl] / c.period_s - 1) ** 2, axis=1))
        out.append(np.stack([rmse_deg, period_pct], axis=-1))
    return out


def train_group(shape: dict, learning_rates, seeds, train, val, test, max_epochs: int, patience_epochs: int,
                epochs_per_call: int, progress: bool = False) -> list[dict]:
    """Train every (learning rate, seed) of one shape in one vmapped call; one result row per model."""
    config = GeneratorConfig(hidden_layers=shape["hidden_layers"], width=shape["width"],
                             activation=shape["activation"], batch_size=shape["batch_size"],
                             learning_rate=float(learning_rates[0]), max_epochs=max_epochs,
                             patience_epochs=patience_epochs, epochs_per_call=epochs_per_call)
    pairs = [(float(lr), int(s)) for lr in learning_rates for s in seeds]
    result = train_models(config, train, val, [lr for lr, _ in pairs], [s for _, s in pairs], progress=progress)
    val_err, test_err = model_errors(config, result.stats, result.params, [val, test])
    rows = []
    for i, (lr, seed) in enumerate(pairs):
        rows.append(dict(shape, learning_rate=lr, seed=seed, best_epoch=int(result.best_epoch[i]),
                         epochs_run=int(result.epochs_run), val_loss=float(result.best_val_loss[i]),
                         val_rmse_deg=float(val_err[i, 0]), test_rmse_deg=float(test_err[i, 0]),
                         test_period_rmse_pct=float(test_err[i, 1]),
                         group_wall_s=float(result.wall_s), n_models_in_group=len(pairs)))
    return rows


def _hms(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600:d}:{s % 3600 // 60:02d}:{s % 60:02d}"


def run_search(out: Path, corpus_path: Path, grid: dict, max_epochs: int, patience_epochs: int = 300,
               epochs_per_call: int = 50, split_seed: int = 0, test_fraction: float = 0.15,
               val_fraction: float = 0.15, rank_by: str = "val_loss", quick: bool = False,
               verbose: bool = False) -> list[dict]:
    """Run (or resume) the search in ``out``; returns the ranked configurations."""
    t_start = time.time()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    corpus = GaitCorpus.load(corpus_path)
    train, val, test = split_three_ways(corpus, test_fraction, val_fraction, split_seed)
    if max(grid["batch_size"]) > len(train):
        raise ValueError(f"batch size {max(grid['batch_size'])} exceeds the {len(train)} training cycles of "
                         f"{corpus_path}")
    for shape in itertools.product(grid["hidden_layers"], grid["width"], grid["activation"], grid["batch_size"],
                                   grid["learning_rate"]):  # reject a bad grid before hours of training
        GeneratorConfig(**dict(zip(CONFIG_KEYS, shape)), max_epochs=max_epochs, patience_epochs=patience_epochs,
                        epochs_per_call=epochs_per_call)
    if not grid["seeds"]:
        raise ValueError("the grid needs at least one seed")
    info = dict(corpus=str(corpus_path), corpus_sha256=hashlib.sha256(Path(corpus_path).read_bytes()).hexdigest(),
                corpus_synthetic=bool(corpus.metadata.get("synthetic")), corpus_source=corpus.metadata.get("source"),
                n_cycles=len(corpus), n_subjects=len(corpus.subjects), split_seed=split_seed,
                test_fraction=test_fraction, val_fraction=val_fraction, max_epochs=max_epochs,
                patience_epochs=patience_epochs, epochs_per_call=epochs_per_call,
                n_train_subjects=len(train.subjects), n_val_subjects=len(val.subjects),
                n_test_subjects=len(test.subjects), train_subjects=train.subjects, val_subjects=val.subjects,
                test_subjects=test.subjects, quick=quick)
    settings_path = out / "search.json"
    if settings_path.is_file():
        old = json.loads(settings_path.read_text())
        diff = {k: (old.get(k), info[k]) for k in COMPARABLE if old.get(k) != info[k]}
        if diff:
            raise ValueError(f"{out} holds a search run under other settings {diff} (old, new); results would not "
                             f"be comparable: use another --out")
    info["grid"] = {k: list(v) for k, v in grid.items()}
    settings_path.write_text(json.dumps(info, indent=1))
    write_run_info(out / "run.json", dict(info, rank_by=rank_by), seed=split_seed)

    csv_path = out / "results.csv"
    rows = read_results(csv_path)
    done = completed_groups(rows, grid["learning_rate"], grid["seeds"])
    shapes = [dict(zip(GROUP_KEYS, v)) for v in itertools.product(
        grid["hidden_layers"], grid["width"], grid["activation"], grid["batch_size"])]
    todo = [s for s in shapes if tuple(s[k] for k in GROUP_KEYS) not in done]
    n_models = len(grid["learning_rate"]) * len(grid["seeds"])
    print(f"search: {len(shapes)} groups x {n_models} models (lr {list(grid['learning_rate'])} x seeds "
          f"{list(grid['seeds'])}), up to {max_epochs} epochs; {len(shapes) - len(todo)} groups already in "
          f"{csv_path}, {len(todo)} to train. Subjects: train {len(train.subjects)}, val {len(val.subjects)}, "
          f"test {len(test.subjects)}{'  [synthetic-from-normative corpus]' if info['corpus_synthetic'] else ''}",
          flush=True)
    # rough cost model for the ETA: per epoch, multiply-adds of all training cycles plus a fixed overhead per
    # optimiser step; its scale is fitted to the groups run so far, epochs taken as their mean so far
    def cost(s):
        n_par = 3 * s["width"] + (s["hidden_layers"] - 1) * s["width"] ** 2 + s["width"] * 205
        return n_par * len(train) + 2e5 * (len(train) // s["batch_size"])
    spent, spent_cost = 0.0, 0.0
    for gi, shape in enumerate(todo):
        label = (f"{shape['hidden_layers']} x {shape['width']} {shape['activation']}, batch {shape['batch_size']}")
        print(f"[{gi + 1}/{len(todo)}] {label}: training {n_models} models ...", flush=True)
        t0 = time.time()
        new = train_group(shape, grid["learning_rate"], grid["seeds"], train, val, test, max_epochs,
                          patience_epochs, epochs_per_call, progress=verbose)
        dt = time.time() - t0
        key = tuple(shape[k] for k in GROUP_KEYS)
        rows = [r for r in rows if group_key(r) != key] + new  # drop a partial earlier attempt of this group
        write_results(csv_path, rows)
        (out / "results.md").write_text(format_markdown(rank_configurations(rows, rank_by), info, rank_by))
        spent += dt
        spent_cost += cost(shape) * new[0]["epochs_run"]
        per_cost_epoch = spent / spent_cost
        mean_epochs = np.mean([r["epochs_run"] for r in rows])
        remaining = per_cost_epoch * mean_epochs * sum(cost(s) for s in todo[gi + 1:])
        best = min(new, key=lambda r: r[rank_by])
        print(f"[{gi + 1}/{len(todo)}] {label}: {new[0]['epochs_run']} epochs in {dt:.1f} s; best of group "
              f"lr {best['learning_rate']:g} seed {best['seed']}: val loss {best['val_loss']:.4f}, val RMSE "
              f"{best['val_rmse_deg']:.2f} deg, test RMSE {best['test_rmse_deg']:.2f} deg; elapsed "
              f"{_hms(time.time() - t_start)}, ETA {_hms(remaining)}", flush=True)
    ranked = rank_configurations(rows, rank_by)
    (out / "results.md").write_text(format_markdown(ranked, info, rank_by))
    if not csv_path.is_file():
        write_results(csv_path, rows)
    print(f"done in {_hms(time.time() - t_start)}: {len(rows)} models in {csv_path}; ranking in {out / 'results.md'}")
    for e in ranked[:5]:
        print(f"  {e['rank']:3d}. {e['hidden_layers']} x {e['width']} {e['activation']}, batch {e['batch_size']}, "
              f"lr {e['learning_rate']:g}: val loss {_pm(e['val_loss_mean'], e['val_loss_sd'])}, val RMSE "
              f"{_pm(e['val_rmse_deg_mean'], e['val_rmse_deg_sd'], '{:.2f}')} deg, test RMSE "
              f"{_pm(e['test_rmse_deg_mean'], e['test_rmse_deg_sd'], '{:.2f}')} deg")
    return ranked


def _list(kind):
    return lambda s: tuple(kind(v) for v in s.split(","))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--corpus", type=Path, default=DEFAULT_CORPUS)
    p.add_argument("--quick", action="store_true",
                   help=f"smoke grid {QUICK_GRID}, {QUICK_MAX_EPOCHS} epochs (overrides below still apply)")
    p.add_argument("--layers", type=_list(int), default=None, help="e.g. 1,2,3")
    p.add_argument("--widths", type=_list(int), default=None, help="e.g. 128,256,512")
    p.add_argument("--lrs", type=_list(float), default=None, help="e.g. 1e-3,1e-4,1e-5")
    p.add_argument("--batches", type=_list(int), default=None, help="e.g. 32,64,128")
    p.add_argument("--activations", type=_list(str), default=None, help="e.g. relu,tanh")
    p.add_argument("--seeds", type=int, default=None, help="number of seeds (0..N-1)")
    p.add_argument("--max-epochs", type=int, default=None)
    p.add_argument("--patience-epochs", type=int, default=300)
    p.add_argument("--epochs-per-call", type=int, default=50)
    p.add_argument("--split-seed", type=int, default=0, help="subject split seed (as train.py's --seed)")
    p.add_argument("--rank-by", choices=RANK_METRICS, default="val_loss")
    p.add_argument("--verbose", action="store_true", help="print training progress within each group")
    args = p.parse_args(argv)
    grid = dict(QUICK_GRID if args.quick else PAPER_GRID)
    for key, arg in (("hidden_layers", args.layers), ("width", args.widths), ("learning_rate", args.lrs),
                     ("batch_size", args.batches), ("activation", args.activations)):
        if arg is not None:
            grid[key] = arg
    if args.seeds is not None:
        grid["seeds"] = tuple(range(args.seeds))
    max_epochs = args.max_epochs or (QUICK_MAX_EPOCHS if args.quick else PAPER_MAX_EPOCHS)
    return run_search(args.out, args.corpus, grid, max_epochs, args.patience_epochs, args.epochs_per_call,
                      args.split_seed, rank_by=args.rank_by, quick=args.quick, verbose=args.verbose)


if __name__ == "__main__":
    main()
