"""Train a gait generator.

    python -m mjx_biped.gait.train [--corpus FILE.npz] [--out FILE.msgpack] [--seed 0]
    python -m mjx_biped.gait.train --out assets/gait/generator.msgpack --replace-shipped   # the one env loads

By default it writes a new ``runs/gait/generator-<UTC>.msgpack``; the shipped generator is replaced only with
``--replace-shipped``.

Defaults: the shipped synthetic-from-normative corpus and the paper's best architecture (2 x 512 ReLU,
Adam 1e-4, batch 64, early stopping). Subjects are split three ways: ``test`` (reported by
``mjx_biped.gait.evaluate``, never seen in training), ``val`` (early stopping) and the rest for training;
the split is stored in the generator's metadata. Beside the generator it writes ``<out>.run.json``
(config, versions, seed) and ``<out>.curve.png`` (training curve).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
from pathlib import Path

import jax
import jax.numpy as jnp

from mjx_biped import ASSETS_DIR
from mjx_biped.gait.cycles import GaitCorpus
from mjx_biped.gait.generator import GeneratorConfig, split_by_subject, train_models
from mjx_biped.gait.reference import DEFAULT_GENERATOR, Generator
from mjx_biped.provenance import write_run_info

DEFAULT_CORPUS = ASSETS_DIR / "gait" / "normative_corpus.npz"


def split_three_ways(corpus: GaitCorpus, test_fraction: float, val_fraction: float, seed: int):
    rest, test = split_by_subject(corpus, test_fraction, seed)
    train, val = split_by_subject(rest, val_fraction / (1.0 - test_fraction), seed + 1)
    return train, val, test


def train_generator(corpus_path: Path, config: GeneratorConfig, seed: int, test_fraction: float = 0.15,
                    val_fraction: float = 0.15, progress: bool = True):
    corpus = GaitCorpus.load(corpus_path)
    train, val, test = split_three_ways(corpus, test_fraction, val_fraction, seed)
    print(f"corpus {corpus_path}: {len(corpus)} cycles, {len(corpus.subjects)} subjects "
          f"(train {len(train.subjects)}, val {len(val.subjects)}, test {len(test.subjects)})"
          f"{'  [synthetic]' if corpus.metadata.get('synthetic') else ''}", flush=True)
    result = train_models(config, train, val, [config.learning_rate], [seed], progress=progress)
    metadata = {
        "corpus": str(corpus_path), "corpus_sha256": hashlib.sha256(Path(corpus_path).read_bytes()).hexdigest(),
        "corpus_synthetic": bool(corpus.metadata.get("synthetic")), "corpus_source": corpus.metadata.get("source"),
        "seed": seed, "train_subjects": train.subjects, "val_subjects": val.subjects, "test_subjects": test.subjects,
        "best_val_loss": float(result.best_val_loss[0]), "best_epoch": int(result.best_epoch[0]),
        "epochs_run": result.epochs_run, "wall_s": result.wall_s,
    }
    gen = Generator(jax.tree.map(jnp.asarray, result.params[0]), result.stats, config, metadata)
    return gen, result


def plot_curve(result, path: Path, title: str):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.semilogy(result.history["train_loss"][:, 0], label="train")
    ax.semilogy(result.history["val_loss"][:, 0], label="validation (held-out subjects)")
    ax.axvline(int(result.best_epoch[0]), color="k", lw=0.8, ls="--", label="best epoch")
    ax.set_xlabel("epoch"); ax.set_ylabel("standardised loss"); ax.set_title(title, fontsize=9)
    ax.legend(); fig.tight_layout(); fig.savefig(path, dpi=120); plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--corpus", type=Path, default=DEFAULT_CORPUS)
    p.add_argument("--out", type=Path, default=None,
                   help=f"generator file to write (default: a new runs/gait/generator-<UTC>.msgpack; the shipped "
                        f"{DEFAULT_GENERATOR.name} only with --replace-shipped)")
    p.add_argument("--replace-shipped", action="store_true",
                   help="allow --out to replace a shipped file under assets/")
    p.add_argument("--seed", type=int, default=0)
    for f in dataclasses.fields(GeneratorConfig):
        p.add_argument("--" + f.name.replace("_", "-"), type=type(f.default), default=f.default)
    args = p.parse_args(argv)
    config = GeneratorConfig(**{f.name: getattr(args, f.name) for f in dataclasses.fields(GeneratorConfig)})
    from mjx_biped.provenance import check_not_shipped, default_output
    try:
        args.out = check_not_shipped(args.out or default_output("gait/generator", ".msgpack"), args.replace_shipped)
    except FileExistsError as e:
        p.error(str(e))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    gen, result = train_generator(args.corpus, config, args.seed)
    gen.save(args.out)
    write_run_info(args.out.with_name(args.out.name + ".run.json"), dataclasses.asdict(config), args.seed)
    tag = "synthetic-from-normative corpus" if gen.metadata["corpus_synthetic"] else "corpus"
    plot_curve(result, args.out.with_name(args.out.name + ".curve.png"),
               f"gait generator training ({tag}: {args.corpus.name})")
    print(f"wrote {args.out} (best val loss {result.best_val_loss[0]:.4f} at epoch {result.best_epoch[0]}, "
          f"{result.epochs_run} epochs, {result.wall_s:.0f} s)")


if __name__ == "__main__":
    main()
