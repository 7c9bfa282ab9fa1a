"""The command-line flags of the evaluation's pools and MJX solver options, shared by ``eval.py`` and
``bench/eval_throughput.py``. No heavy imports: ``eval.py`` parses its flags before MuJoCo is imported (it
chooses ``MUJOCO_GL`` first)."""

from __future__ import annotations

MERGE_CHOICES = {"auto": None, "on": "all", "terrain": "terrain", "off": "off"}   # --merge-table -> merge_table


def add_pool_arguments(parser):
    """Add --noisy-contact, --merge-table, --shrink, --solver-loop, --cholesky and --linesearch to the argparse
    parser, in an "advanced" group listed after the everyday flags (returned, for more such flags);
    ``pool_options`` turns them into ``EvalConfig`` fields."""
    p = parser.add_argument_group("advanced: pools and MJX solver (the defaults suit a CPU and a GPU alike)")
    p.add_argument("--noisy-contact", choices=("planes", "hfield"), default="planes",
                   help="ground contact of the noisy planes: per-sphere tangent planes (default) or MuJoCo's "
                        "height field (see mjx_biped.terrain)")
    p.add_argument("--merge-table", choices=tuple(MERGE_CHOICES), default="auto",
                   help="pools of the Table-1 demos: on = velocity, rotation and noisy as one pool on the "
                        "noisy-planes environment; terrain = velocity + rotation as one pool on the plane, noisy "
                        "alone; off = one pool per demo (auto: on on a GPU, off on a CPU; see "
                        "mjx_biped.eval.suite)")
    p.add_argument("--shrink", choices=("auto", "on", "off"), default="auto",
                   help="shrink a pool's batch as its trials finish (one compilation per size, all compiled "
                        "in parallel at the start; auto: on on a GPU, where it saves more than the compilations "
                        "cost, off on a CPU; docs/performance.md)")
    p.add_argument("--solver-loop", choices=("while", "fixed"), default="while",
                   help="MJX's solver iterations as its while_loop (default) or a fixed-trip scan with the same "
                        "result and no GPU predicate reads (see mjx_biped.mjx_solver)")
    p.add_argument("--cholesky", choices=("auto", "xla", "unrolled"), default="auto",
                   help="MJX's Cholesky solves (mass matrix, Newton step): its cho_factor/cho_solve (xla) or the "
                        "same factorisation written out for XLA to fuse (unrolled; auto: unrolled on a GPU, where "
                        "it is faster, xla on a CPU; see mjx_biped.mjx_solver)")
    p.add_argument("--linesearch", choices=("scan", "while"), default="scan",
                   help="MJX's line-search loop: its fixed-length scan (default) or a while_loop with the same "
                        "updates that stops when the batch has converged (see mjx_biped.mjx_solver)")
    return p


def pool_options(args) -> dict:
    """``EvalConfig`` fields from the flags of ``add_pool_arguments``."""
    return {"noisy_contact": args.noisy_contact, "merge_table": MERGE_CHOICES[args.merge_table],
            "shrink": {"auto": None, "on": True, "off": False}[args.shrink], "solver_loop": args.solver_loop,
            "cholesky": None if args.cholesky == "auto" else args.cholesky, "linesearch": args.linesearch}
