#!/usr/bin/env python
"""Throughput of the evaluation grids: grid size, rollouts/s, env steps/s and wall time per pool.

    python bench/eval_throughput.py                         # full Table-1 grid, untrained config1 policy
    python bench/eval_throughput.py --checkpoint RUN_DIR    # a trained policy (early stop then applies)
    python bench/eval_throughput.py --quick                 # CPU-sized grid
    python bench/eval_throughput.py --policies 15           # + 15 policies' grids as one batch, beside one's
    python bench/eval_throughput.py --policies 15 --skip-one  # the batch alone (run the baseline as its own process)

A pool is one batched rollout: a demo, or on a GPU (``--merge-table auto`` = ``on``) the three Table-1 demos
together on the noisy planes (``terrain``: velocity + rotation together, noisy alone; ``mjx_biped.eval.suite``);
``--shrink`` (auto = on on a GPU) shrinks a pool as its trials finish. The whole grid runs twice in
one process: the first run includes compilation ("cold"), the second is timed ("warm"). With an untrained
policy every trial falls within a second, so early stopping (a fallen trial frees its slot) is switched off by
default for untrained policies (--early-stop auto) and the whole horizon of every trial is simulated: the
worst case, what a policy that never falls and never reaches the goal would cost.
Prints a table; not a test.

XLA's GPU options change what a step costs; they are read from ``XLA_FLAGS`` when JAX starts, so compare them
one process each (the header prints the value in effect):

    CB=--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL
    python bench/eval_throughput.py ARGS                              # "default": XLA's own settings
    XLA_FLAGS=$CB python bench/eval_throughput.py ARGS                # "cb": command buffers that include loops
    XLA_FLAGS="$CB --xla_gpu_command_buffer_unroll_loops=true" python bench/eval_throughput.py ARGS
                                                                      # "cb-unroll": loops unrolled into them
    XLA_FLAGS=--xla_gpu_autotune_level=0 python bench/eval_throughput.py ARGS
                                                                      # "noautotune": kernels chosen untimed

(``docs/performance.md`` has what each measured.)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def time_one_policy(ev, pol, args):
    """Cold and warm passes of one policy's grid with the per-pool table; returns (cold_s, warm_s)."""
    t = time.perf_counter()
    cold = ev.evaluate(pol)
    t_cold = time.perf_counter() - t
    print(f"cold pass (compilation included): {t_cold:.1f} s", flush=True)
    t = time.perf_counter()
    warm = ev.evaluate(pol)
    t_warm = time.perf_counter() - t
    more = []
    for _ in range(args.warm_passes - 1):
        t = time.perf_counter()
        ev.evaluate(pol)
        more.append(time.perf_counter() - t)
    print(f"{'pool':<24} {'trials':>7} {'batches':>28} {'segments':>8} {'cold s':>8} {'warm s':>8} {'host s':>7} "
          f"{'rollouts/s':>11} {'env steps/s':>12} {'trial steps/s':>13}")
    tot_trials = tot_steps = tot_useful = 0
    for name, pool in warm["_meta"]["pools"].items():
        w, c = pool["wall_s"], cold["_meta"]["pools"][name]["wall_s"]
        useful = sum(warm["_meta"]["grid_sizes"][d]["trial_steps"] for d in pool["demos"])
        tot_trials += pool["trials"]
        tot_steps += pool["env_steps"]
        tot_useful += useful
        batches = ">".join(str(b) for b in pool["batches"])
        print(f"{name:<24} {pool['trials']:>7} {batches:>28} {pool['segments']:>8} {c:>8.2f} {w:>8.2f} "
              f"{pool['host_s']:>7.2f} "
              f"{pool['trials'] / w:>11.1f} {pool['env_steps'] / w:>12.0f} {useful / w:>13.0f}")
    print(f"{'total':<24} {tot_trials:>7} {'':>28} {'':>8} {t_cold:>8.2f} {t_warm:>8.2f} {'':>7} "
          f"{tot_trials / t_warm:>11.1f} {tot_steps / t_warm:>12.0f} {tot_useful / t_warm:>13.0f}")
    print("env steps = control steps simulated by all slots (10 physics steps each); trial steps = those that "
          "went into a trial's trace")
    for name, r in (("cold", cold), ("warm", warm)):
        print(f"{name}: " + "; ".join(f"{d}: " + " ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                                          for k, v in r[d]["scalars"].items())
                                      for d in r if not d.startswith("_")))
    print("segments, per pass and pool (batch size: segments, running slots at their start, ms per control step "
          "min / mean / max; the cold pass's first segment of a size includes its compilation):")
    for label, r in (("cold", cold), ("warm", warm)):
        for name, pool in r["_meta"]["pools"].items():
            by_b = {}
            for b, running, s in pool["segment_log"]:
                by_b.setdefault(b, []).append((running, s * 1e3 / args.segment_steps))
            print(f"  {label} {name}: " + "; ".join(
                f"B={b}: {len(v)} seg, running {max(r for r, _ in v)}-{min(r for r, _ in v)}, "
                f"{min(m for _, m in v):.1f} / {np.mean([m for _, m in v]):.1f} / {max(m for _, m in v):.1f} ms"
                for b, v in by_b.items()))
            print(f"    each segment, ms per control step: "
                  + " ".join(f"{s * 1e3 / args.segment_steps:.1f}" for _, _, s in pool["segment_log"]))
    if more:
        walls = [t_warm] + more
        print(f"warm passes: {' '.join(f'{w:.1f}' for w in walls)} s (median {np.median(walls):.1f} s)")
    print(f"grid size: {tot_trials} trials; wall time: {t_warm:.1f} s warm, {t_cold:.1f} s cold (compilation and "
          f"environment construction included)")
    return t_cold, t_warm


def time_many_policies(ev, pol, args, policy_lib, t_cold=None, t_warm=None):
    """Cold and warm passes of --policies N policies' grids as one batch, beside one policy's times when
    given."""
    import dataclasses
    N = args.policies
    pols = ([dataclasses.replace(pol, label=f"{pol.label} #{i}") for i in range(N)] if args.checkpoint
            else [policy_lib.untrained(args.config, seed=i) for i in range(N)])
    t = time.perf_counter()
    ev.evaluate_many(pols)
    many_cold = time.perf_counter() - t
    # Printed at once: a run cut short by a time limit still reports the cold pass of the batch.
    print(f"{N} policies as one batch, cold pass (compilation included): {many_cold:.1f} s", flush=True)
    t = time.perf_counter()
    many = ev.evaluate_many(pols)
    many_warm = time.perf_counter() - t
    print(f"{N} policies as one batch, warm pass: {many_warm:.1f} s", flush=True)
    for name, pool in many[0]["_meta"]["pools"].items():
        print(f"  pool {name}: {pool['trials']} trials, batches {'>'.join(str(b) for b in pool['batches'])}, "
              f"{pool['wall_s']:.1f} s warm")
    if t_warm is not None:
        print(f"{'':24} {'one policy':>12} {f'{N} as one batch':>16}")
        print(f"{'cold s':24} {t_cold:12.1f} {many_cold:16.1f}")
        print(f"{'warm s':24} {t_warm:12.1f} {many_warm:16.1f}")
        print(f"{N} policies' grids in {many_warm / t_warm:.2f} x one policy's warm time, {many_cold / t_cold:.2f} x "
              f"its cold time ({N * t_warm / many_warm:.2f} x the policies per second warm)")


def main(argv=None) -> int:
    from mjx_biped.eval import cli
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__[__doc__.index("XLA's GPU"):],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", help="a checkpoint path (default: an untrained config1 policy)")
    p.add_argument("--config", default="config1", help="configuration of the untrained policy")
    p.add_argument("--demos", default="velocity,rotation,noisy", help="comma-separated (default: the Table-1 demos)")
    p.add_argument("--quick", action="store_true")
    p.add_argument("--trials", type=int, default=None)
    p.add_argument("--max-batch", type=int, default=None)
    p.add_argument("--early-stop", choices=("auto", "on", "off"), default="auto",
                   help="auto: off for an untrained policy, on for a checkpoint")
    p.add_argument("--segment-steps", type=int, default=100)
    p.add_argument("--duration-s", type=float, default=None,
                   help="override every demo's duration (per-step cost measurements only: not the real grid)")
    p.add_argument("--no-share-batch", action="store_true",
                   help="run each demo at its own batch size (one compilation per demo, no padding)")
    cli.add_pool_arguments(p)
    p.add_argument("--skip-one", action="store_true",
                   help="with --policies N: skip the one-policy passes and time only the N-policy batch (for a time "
                        "limit that cannot hold both; run the one-policy baseline as its own process on the same "
                        "machine)")
    p.add_argument("--compile-cache", metavar="DIR", help="persistent XLA compilation cache")
    p.add_argument("--warm-passes", type=int, default=1,
                   help="run the warm pass this many times and print each one's wall time (the table is the first)")
    p.add_argument("--policies", type=int, default=1, metavar="N",
                   help="also evaluate N policies as one batch per pool (Evaluator.evaluate_many: untrained seeds "
                        "0..N-1 of --config, or --checkpoint N times) and print its wall time beside one policy's")
    args = p.parse_args(argv)
    if args.policies < 1:
        p.error(f"--policies {args.policies}: expected >= 1")
    if args.skip_one and args.policies < 2:
        p.error(f"--skip-one needs --policies N with N >= 2 (got --policies {args.policies})")
    if args.warm_passes < 1:
        p.error(f"--warm-passes {args.warm_passes}: expected >= 1")
    if args.compile_cache:
        from mjx_biped import compile_cache
        compile_cache.enable(args.compile_cache)
    import jax
    from mjx_biped.eval import policy as policy_lib, suite
    pol = policy_lib.load(args.checkpoint) if args.checkpoint else policy_lib.untrained(args.config)
    early = {"on": True, "off": False, "auto": bool(args.checkpoint)}[args.early_stop]
    demos = tuple(d for d in args.demos.split(",") if d)
    cfg = suite.EvalConfig(demos=demos, quick=args.quick, trials=args.trials, max_batch=args.max_batch,
                           segment_steps=args.segment_steps, progress=False, early_stop=early,
                           share_batch=not args.no_share_batch, **cli.pool_options(args)).resolved()
    ev = suite.Evaluator(cfg, log=lambda *a: None)
    if args.duration_s is not None:
        import dataclasses
        ev.demos = [dataclasses.replace(d, duration_s=args.duration_s, warmup_s=min(d.warmup_s, args.duration_s / 2))
                    for d in ev.demos]
        print(f"NOTE: every demo shortened to {args.duration_s} s (per-step cost measurement, not the real grid)")
    print(f"device: {jax.devices()[0].device_kind} ({jax.default_backend()}), policy: {pol.label}, "
          f"early stop: {early}, segment: {args.segment_steps} steps, noisy contact: {args.noisy_contact}, "
          f"merge table: {cfg.merge_table}, shrink: {cfg.shrink}, solver loop: {cfg.solver_loop}, "
          f"cholesky: {cfg.cholesky}, linesearch: {cfg.linesearch}, XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}",
          flush=True)
    t_cold = t_warm = None
    if not args.skip_one:
        t_cold, t_warm = time_one_policy(ev, pol, args)
    if args.policies > 1:
        time_many_policies(ev, pol, args, policy_lib, t_cold, t_warm)
    return 0


if __name__ == "__main__":
    sys.exit(main())
