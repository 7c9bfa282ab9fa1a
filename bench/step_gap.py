"""Where a control step of the evaluation's rollout costs more than the environment bench's (diagnostic).

A noisy control step can cost more inside ``eval.py``'s pool than in ``bench/env_throughput.py --policy`` (30
steps from a fresh reset; the gap measured is in docs/performance.md). This times the same policy +
environment scan in the variants between the two, one row each, same batch:
  A  bench-style: 30 steps, records the reward only, from ``env.reset``'s random training episodes
  B  as A from the noisy demo's trials (its speeds, planes, amplitudes)
  C  as B, 100 steps recording what the evaluation records (``rollout.record``)
  D  as A from the states 500 steps later (walking or fallen robots)
  E  the evaluation's own compiled segment (``Rollout._run_segment``) from B's states
  F  ``Rollout.run_many`` of the noisy demo cut to ``--run-s`` seconds (its per-segment log, mean)
  G  E's segment called ``--chain`` times in a row, each from the last one's states (the grid's sequence
     without the bookkeeping between segments): ms per step of the first, the middle and the last call

    python bench/step_gap.py --checkpoint assets/archive/h100_gpu_paper/config1 --num-envs 4800
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_biped.env import BipedEnv
from mjx_biped.eval import demos as demos_lib
from mjx_biped.eval import policy as policy_lib
from mjx_biped.eval import rollout as rollout_lib
from mjx_biped.eval import suite


def _best_s(fn, repeats: int = 2) -> float:
    jax.block_until_ready(fn())
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--num-envs", type=int, default=4800)
    p.add_argument("--later-steps", type=int, default=500, help="steps before row D's states")
    p.add_argument("--rows", default="ABCDEFG", help="which rows to time")
    p.add_argument("--run-s", type=float, default=3.0, help="row F's trial duration")
    p.add_argument("--chain", type=int, default=20, help="row G's segment calls")
    a = p.parse_args()
    pol = policy_lib.load(a.checkpoint)
    noisy = demos_lib.make_demos(("noisy",))[0]
    cfg = suite.EvalConfig().resolved()
    env = BipedEnv(suite.env_config_for(pol, "noisy", (noisy,), solver=cfg.solver_options()))
    B = a.num_envs

    def make(steps, recfn):
        return jax.jit(rollout_lib.policy_scan(env, pol, steps, recfn))

    keys = jax.random.split(jax.random.PRNGKey(0), B)
    rand = jax.jit(jax.vmap(env.reset))(keys)
    rp = noisy.reset_params(env.config.command.knots)
    idx = np.arange(B) % noisy.size
    ro = rollout_lib.Rollout(env, pol)
    demo = ro._reset(keys, *(jnp.asarray(rp[k][idx]) for k in rollout_lib.RESET_KEYS))
    carry = pol.nets.initial_carry(B)
    first = jnp.ones((B,), jnp.float32)
    args = (pol.params, pol.normalizer)
    short, long_ = make(30, lambda s: s.reward), make(100, rollout_lib.record)
    later = (make(a.later_steps, lambda s: s.reward)(*args, rand, carry, first)[0][0] if "D" in a.rows
             else None)
    print(f"device: {jax.devices()[0].device_kind}, {B} envs, policy {pol.label}, solver {cfg.solver_options()}")
    print(f"{'row':<4} {'variant':<58} {'ms/step':>8}")
    rows = [("A", "30 steps, reward only, env.reset's episodes", 30, lambda: short(*args, rand, carry, first)),
            ("B", "30 steps, reward only, the noisy demo's trials", 30, lambda: short(*args, demo, carry, first)),
            ("C", "100 steps, rollout.record, the noisy demo's trials", 100, lambda: long_(*args, demo, carry, first)),
            ("D", f"30 steps, reward only, {a.later_steps} steps after A's reset", 30,
             lambda: short(*args, later, carry, first))]
    rows.append(("E", "Rollout._run_segment (100 steps), the noisy demo's trials", ro.segment_steps,
                 lambda: ro._run_segment(pol, demo, carry, first)))
    for name, what, steps, fn in rows:
        if name in a.rows:
            print(f"{name:<4} {what:<58} {1e3 * _best_s(fn) / steps:>8.2f}", flush=True)
    S = ro.segment_steps
    if "F" in a.rows and B != noisy.size:
        print(f"F    needs --num-envs {noisy.size} (the noisy grid's trials, one batch)")
    elif "F" in a.rows:
        short_demo = dataclasses.replace(noisy, duration_s=a.run_s, warmup_s=min(noisy.warmup_s, a.run_s / 2))
        res = ro.run_many([short_demo], pol, batch=B, early_stop=True)[noisy.name]
        ms = [1e3 * t / S for _, _, t in res["segment_log"]]
        what = f"run_many, {a.run_s} s trials, {len(ms)} segments (ms: " + " ".join(f"{m:.1f}" for m in ms) + ")"
        print(f"{'F':<4} {what:<58} {np.mean(ms):>8.2f}", flush=True)
    if "G" in a.rows:
        state, c = demo, carry
        ms = []
        for i in range(a.chain):
            t0 = time.perf_counter()
            state, c, recs = ro._run_segment(pol, state, c, first if i == 0 else jnp.zeros_like(first))
            jax.block_until_ready(recs)
            ms.append(1e3 * (time.perf_counter() - t0) / S)
        print(f"{'G':<4} {f'{a.chain} chained segments, ms/step first / middle / last':<58} "
              f"{ms[0]:>8.2f} {ms[len(ms) // 2]:>8.2f} {ms[-1]:>8.2f}  (all: {' '.join(f'{m:.1f}' for m in ms)})",
              flush=True)


if __name__ == "__main__":
    main()
