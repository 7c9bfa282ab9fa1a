"""Training throughput beside the environment's own step rate, at the same num_envs, in one run.

    python bench/train_throughput.py                                   # GPU: config1, preset gpu-human (15 M steps)
    python bench/train_throughput.py --preset gpu --total-steps 3000000                 # another recipe, shorter
    python bench/train_throughput.py --env toy --preset cpu-smoke --num-envs 256        # CPU, quick
    python bench/train_throughput.py --env-override solver.cholesky=unrolled --env-override solver.linesearch=while
    python bench/train_throughput.py --config config2 --num-envs 4096 --unroll-length 2 --sequence-unroll 2
    python bench/train_throughput.py --config config1 config2 config3 --num-envs 4096 --unroll-length 2  # side by side
    python bench/train_throughput.py --population 6                    # + 6 seeds as one program, side by side
    python bench/train_throughput.py --population 6 --population-configs config1 decay025 decay05 norsi ppo_baseline

Prints, for the device it runs on:
  env only  : the wrapped, vmapped environment stepped with uniform random actions in [-1, 1] inside one
              jitted lax.scan of unroll_length steps (the same wrappers and per-update resets the trainer
              uses, no policy, no learning): compile time and steps/s after compilation;
  training  : train.py's trainer (rollout + GAE + SGD epochs, one jitted update) for --total-steps, no
              checkpoints or files: wall time including compilation, split into imports, build (env and
              networks, Python), time to the end of the first update (compilation) and the updates after it,
              and steps/s over the updates after the first; "process" adds the Python start before main();
  and training steps/s as a fraction of env-only steps/s;
  several ``--config`` names: each trained in turn at the same sizes and printed side by side, with its training
              steps/s as a fraction of the first configuration's (the env-only rate is the first's: the
              configurations share the environment);
  population (``--population N``): the same training for seeds 0..N-1 as one program (``train.py --seeds``),
              or N members cycling over ``--population-configs`` (configurations that differ in environment
              numbers only, one program; seeds 0, 1, ... per configuration), its wall time including build and compilation beside the single run's, the work per wall
              second relative to the single run, and the device's peak memory after each (GPU only).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

T_PROCESS0 = time.perf_counter()

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def env_only_rate(trainer_obj, num_envs: int, unroll_length: int, seconds: float, seed: int = 0):
    import jax
    import jax.numpy as jnp

    from mjx_biped.ppo import rollout

    env = trainer_obj.env
    A = int(trainer_obj.raw_env.action_size)

    def chunk(state, key):
        k_reset, k_act = jax.random.split(key)
        reset_state = env.reset(jax.random.split(k_reset, num_envs))

        def body(st, k):
            st = rollout.tree_where(st.done, reset_state, st)
            st = rollout.set_progress(st, 0.5)
            nst = env.step(st, jax.random.uniform(k, (num_envs, A), minval=-1.0, maxval=1.0))
            return nst, jnp.sum(nst.reward)
        state, r = jax.lax.scan(body, state, jax.random.split(k_act, unroll_length))
        return state, jnp.sum(r)

    chunk = jax.jit(chunk, donate_argnums=0)
    key = jax.random.PRNGKey(seed)
    t0 = time.perf_counter()
    state = jax.jit(env.reset)(jax.random.split(key, num_envs))
    state, r = chunk(state, jax.random.fold_in(key, 0))
    jax.block_until_ready(r)
    compile_s = time.perf_counter() - t0
    n, t1 = 0, time.perf_counter()
    while True:
        state, r = chunk(state, jax.random.fold_in(key, n + 1))
        n += 1
        if n % 4 == 0:
            jax.block_until_ready(r)
            if time.perf_counter() - t1 > seconds:
                break
    jax.block_until_ready(r)
    dt = time.perf_counter() - t1
    return dict(compile_s=compile_s, steps_per_s=n * num_envs * unroll_length / dt, steps=n * num_envs * unroll_length)


def train_once(cfg) -> dict:
    """Build and train one configuration with no files written; its timings (the trainer kept for env-only)."""
    from mjx_biped.ppo import trainer
    p = cfg.ppo
    print(f"{cfg.name} on {cfg.env} {cfg.env_overrides}: {p.num_envs} envs x {p.unroll_length} steps = "
          f"{p.samples_per_update} samples/update, minibatch {p.minibatch_size}, {p.num_epochs} epochs, "
          f"{p.num_updates} updates"
          + (f", sequence_unroll {cfg.network.sequence_unroll}" if cfg.network.recurrent else ""), flush=True)
    t0 = time.perf_counter()
    tr = trainer.build(cfg)
    build_s = time.perf_counter() - t0
    _, _, hist = trainer.train(cfg, None, progress_line=False, trainer=tr)
    train_wall = time.perf_counter() - t0
    print(f"{cfg.name}: {hist[-1]['steps_per_s']:,.0f} steps/s after the first update, {train_wall:.1f} s wall "
          f"with build and compilation", flush=True)     # printed now: a later configuration may be cut off
    return dict(trainer=tr, config=cfg.name, env=cfg.env, num_envs=p.num_envs, unroll_length=p.unroll_length,
                minibatch_size=p.minibatch_size, epochs=p.num_epochs, num_updates=len(hist),
                total_steps=p.num_updates * p.samples_per_update, train_wall_s=train_wall,
                train_first_update_s=hist[0]["wall_s"] + build_s,    # train()'s clock starts after build here
                train_steps_per_s=hist[-1]["steps_per_s"], build_s=build_s,
                process_to_train_end_s=time.perf_counter() - T_PROCESS0, env_overrides=cfg.env_overrides,
                sequence_unroll=cfg.network.sequence_unroll, final_episode_reward=hist[-1]["episode/reward"])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", nargs="+", default=["config1"],
                    help="one or more configurations, trained in turn and printed side by side")
    ap.add_argument("--env", default="biped")
    ap.add_argument("--preset", default="gpu-human", help="train.py's size preset the run starts from")
    ap.add_argument("--num-envs", type=int)
    ap.add_argument("--unroll-length", type=int)
    ap.add_argument("--minibatch-size", type=int)
    ap.add_argument("--epochs", type=int)
    ap.add_argument("--total-steps", type=int)
    ap.add_argument("--env-override", action="append", default=[], metavar="PATH=VALUE",
                    help="an environment-config field, as train.py's (e.g. solver.cholesky=unrolled); repeatable")
    ap.add_argument("--sequence-unroll", type=int, help="LSTM configurations: network.sequence_unroll (speed only)")
    ap.add_argument("--env-seconds", type=float, default=10.0, help="how long to time env-only stepping")
    ap.add_argument("--population", type=int, default=0, metavar="N",
                    help="also train N seeds as one population and print it beside the single run")
    ap.add_argument("--population-configs", nargs="+", metavar="NAME",
                    help="the population's members cycle over these configurations (default: --config's seeds)")
    ap.add_argument("--json", help="also write the numbers to this file")
    args = ap.parse_args(argv)

    t_import = time.perf_counter()
    import jax

    from mjx_biped.ppo import configs
    imports_s = time.perf_counter() - t_import

    over = {k: v for k, v in dict(num_envs=args.num_envs, unroll_length=args.unroll_length,
                                  minibatch_size=args.minibatch_size, num_epochs=args.epochs,
                                  total_env_steps=args.total_steps).items() if v is not None}
    env_over = dict(configs.parse_env_override(x) for x in args.env_override)
    net_over = {} if args.sequence_unroll is None else dict(sequence_unroll=args.sequence_unroll)

    def bench_config(name, log=print):     # no checkpoints or logs; the CPU Cholesky guard as in train.py
        return configs.cpu_safe_cholesky(configs.make_config(
            name, preset=args.preset, env=args.env, checkpoint_every_updates=0, log_every_updates=10**9,
            ppo_overrides=over, env_overrides=env_over, network_overrides=net_over), jax.default_backend(),
            len(jax.devices()), log=log)
    cfgs = [bench_config(n) for n in args.config]
    for c in cfgs:
        configs.validate(c, len(jax.devices()))
    dev = jax.devices()[0]
    print(f"device: {dev.device_kind} x {len(jax.devices())} ({jax.default_backend()}), jax {jax.__version__}")
    runs = [train_once(c) for c in cfgs]
    cfg, p = cfgs[0], cfgs[0].ppo
    env_r = env_only_rate(runs[0]["trainer"], p.num_envs, p.unroll_length, args.env_seconds)
    for r in runs:
        del r["trainer"]
        r.update(env_steps_per_s=env_r["steps_per_s"], env_compile_s=env_r["compile_s"],
                 ratio=r["train_steps_per_s"] / env_r["steps_per_s"],
                 ratio_to_first_config=r["train_steps_per_s"] / runs[0]["train_steps_per_s"])
    print()
    print(f"{'':28s}{'env only':>16s}" + "".join(f"{c.name:>16s}" for c in cfgs))
    print(f"{'steps/s (after compile)':28s}{env_r['steps_per_s']:16,.0f}"
          + "".join(f"{r['train_steps_per_s']:16,.0f}" for r in runs))
    print(f"{'compile / first update s':28s}{env_r['compile_s']:16.1f}"
          + "".join(f"{r['train_first_update_s']:16.1f}" for r in runs))
    print(f"{'training wall s':28s}{'':16s}" + "".join(f"{r['train_wall_s']:16.1f}" for r in runs))
    print(f"{'training / env-only':28s}{'':16s}"
          + "".join(f"{r['ratio']:16.1%}" for r in runs))
    if len(runs) > 1:
        print(f"{'training / ' + cfg.name:28s}{'':16s}"
              + "".join(f"{r['ratio_to_first_config']:16.1%}" for r in runs))
    for c, r in zip(cfgs, runs):
        print(f"{c.name}: {r['total_steps']:,} steps in {r['train_wall_s']:.1f} s wall including build and "
              f"compilation (final episode reward {r['final_episode_reward']:.1f})")
        print(f"  = build {r['build_s']:.1f} s + to the end of update 1 {r['train_first_update_s'] - r['build_s']:.1f} s"
              f" + {r['num_updates'] - 1} more updates {r['train_wall_s'] - r['train_first_update_s']:.1f} s"
              + (f"; imports before it {imports_s:.1f} s; process to its end {r['process_to_train_end_s']:.1f} s"
                 if r is runs[0] else ""))
    res = dict(runs[0], imports_s=imports_s, device=dev.device_kind, num_devices=len(jax.devices()),
               preset=args.preset)
    if len(runs) > 1:
        res["configs"] = [dict(r, device=dev.device_kind) for r in runs]
    if args.population > 1:
        names = args.population_configs or [cfg.name]
        members = [dataclasses.replace(bench_config(names[i % len(names)], log=lambda _: None), seed=i // len(names))
                   for i in range(args.population)]
        res["population"] = population_run(members, res["train_wall_s"], res)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
    return res


def peak_memory_bytes():
    import jax
    stats = jax.devices()[0].memory_stats() or {}
    return stats.get("peak_bytes_in_use")


def population_run(cfgs, single_wall_s: float, single: dict) -> dict:
    """Train the member configs as one program; print its wall time beside the single run's."""
    from mjx_biped.ppo import population, trainer
    members = len(cfgs)
    mem_single = peak_memory_bytes()
    t0 = time.perf_counter()
    _, _, hist = trainer.train(cfgs, None, progress_line=False)
    wall = time.perf_counter() - t0
    names = [population.member_name(c) for c in cfgs]
    mem_pop = peak_memory_bytes()
    rate = hist[0][-1]["steps_per_s"]
    gain = members * single_wall_s / wall
    gib = lambda b: f"{b / 2**30:.2f} GiB" if b else "n/a"
    print()
    print(f"{'':28s}{'one run':>16s}{f'{members} members':>16s}")
    print(f"{'wall s (build + compile)':28s}{single_wall_s:16.1f}{wall:16.1f}")
    print(f"{'steps/s, all members':28s}{single['train_steps_per_s']:16,.0f}{rate:16,.0f}")
    print(f"{'peak device memory':28s}{gib(mem_single):>16s}{gib(mem_pop):>16s}")
    rewards = ", ".join(f"{n} {h[-1]['episode/reward']:.1f}" for n, h in zip(names, hist))
    print(f"population: {members} members in {wall / single_wall_s:.2f} x the wall time of one "
          f"= {gain:.2f} x the work per wall second (final episode rewards {rewards})")
    return dict(members=members, member_names=names, wall_s=wall, steps_per_s=rate, work_per_second_vs_single=gain,
                peak_bytes_single=mem_single, peak_bytes_population=mem_pop,
                final_episode_rewards=[h[-1]["episode/reward"] for h in hist])


if __name__ == "__main__":
    main()
