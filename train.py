"""Train a PPO walking policy: ``python train.py --config config1`` (see ``--list`` for every name).

Configurations (network + environment switches): config1 (MLP 256x256), config2 (LSTM 64 -> 256),
config3 (LSTM 256 -> 256), decay025 / decay05 (imitation decay alpha 0.25 / 0.5), norsi (no reference state
initialisation), ppo_baseline (no imitation reward, references observed), noref (no reference at all).
Size presets: gpu-human (15 M steps, 8192 envs x 2 steps, the paper's minibatch of 256, and imitation weights
hip / knee / ankle 1.25 / 1.25 / 0.5 with a torso-upright term and the speed term 1.0: the GPU recipe that
imitates), gpu-paper (the paper's weights, 8192 x 16: walks crouched), gpu (8192 x 20, minibatch 5120: faster,
learns worse), cpu (6 M steps, 256 envs x 20, minibatch 256, the paper's weights: the shipped CPU policy, about
an hour on 2 cores), cpu-smoke (a couple of minutes on a CPU); auto (default) picks gpu-human on a GPU and cpu-smoke otherwise.

Every run directory gets config.json, run.json (config, seed, package versions, devices, git commit),
metrics.csv, TensorBoard events under tb/, and orbax checkpoints under checkpoints/.
``--resume RUN_DIR`` continues a run from its latest checkpoint with its saved config. Ctrl-C (SIGINT) or
SIGTERM checkpoints the last finished update and exits (status 130); an update whose loss or parameters are
non-finite is not applied and stops the run with a named error (status 1; the last checkpoint is kept).
``--config config1 decay025 norsi --seeds 0 1 2`` trains every (configuration, seed) as a population
(``mjx_biped.ppo.population``); a configuration may be a variant with environment overrides of its own,
``config1+reward.contact_weight=0.6`` (``configs.split_variant``), so a sweep of a reward weight over seeds is one
population. Members that differ only in seed and environment numbers (reward weights, decay
alpha, RSI, the imitation-reward and reference switches) are one program; other differences (network, torso
actuation) make separate programs, run one after the other. Member <name> / seed k writes a single run's
directory ``RUN_DIR/<name>/seed<k>`` (exportable alone), ``RUN_DIR/population.json`` lists them, and
``--resume RUN_DIR`` resumes them all (but a member stopped for non-finite values).
``--time-limit-s S`` bounds the wall time of this process (from its start, compilation included): after each
update, when another update and its checkpoint are predicted to end past S seconds, the update just finished is
checkpointed and the run stops with a "time limit" line and exit status 0; the same run continues with
``--resume RUN_DIR`` (and a new limit). A population's programs not started yet start on that resume. The
checks run in Python between updates (``mjx_biped.ppo.time_budget``; until a second update, the next is
predicted to take as long as the first, compilation included); leave a margin for the curve plot and exit.
Multi-host: start the same command on every host with ``--distributed`` (calls
``jax.distributed.initialize()``; coordinator address etc. from the usual JAX environment variables).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import sys
import time
from pathlib import Path


# The flags that set one TrainConfig field: (flag, section, field, type, help, may change on --resume).
# section "ppo" / "network" is that sub-config, "run" a field of TrainConfig itself. The parser, build_config and
# the --resume check all read this one table.
FIELD_FLAGS = (
    ("--num-envs", "ppo", "num_envs", int, "parallel environments", False),
    ("--unroll-length", "ppo", "unroll_length", int, "env steps per environment per update", False),
    ("--minibatch-size", "ppo", "minibatch_size", int, "transitions per minibatch (the paper: 256)", False),
    ("--epochs", "ppo", "num_epochs", int, "PPO epochs per update (the paper: 5)", False),
    ("--total-steps", "ppo", "total_env_steps", int, "total environment steps (the paper: 15 000 000)", False),
    ("--episode-length", "ppo", "episode_length", int, "control steps before truncation (default: the env's)",
     False),
    ("--seed", "run", "seed", int, None, False),
    ("--checkpoint-every", "run", "checkpoint_every_updates", int, "updates between checkpoints (0: only at the "
     "end)", False),
    ("--log-every", "run", "log_every_updates", int, "updates between progress lines", True),
    ("--init-std", "network", "init_std", float, "initial action std (default 1.0, SB3's log_std_init 0)", False),
    ("--action-distribution", "network", "action_distribution", str, "clipped_normal (default, SB3's) or "
     "tanh_normal (brax's)", False),
    ("--sequence-unroll", "network", "sequence_unroll", int, "LSTM configurations: time steps written out per scan "
     "iteration of the training pass (speed only; default 1)", False),
)
# Flags that choose the run rather than one field; none may change on --resume.
RUN_FLAGS = ("--config", "--preset", "--env", "--seeds", "--env-override", "--run-dir")


def _dest(flag: str) -> str:
    return flag[2:].replace("-", "_")


def parse_args(argv=None):
    from mjx_biped import registry
    from mjx_biped.ppo.configs import CONFIGS, SIZE_PRESETS

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=None, nargs="+",
                    help=f"one or more of: {', '.join(CONFIGS)} (default config1; several: a population), "
                         f"or a variant NAME+PATH=VALUE[+PATH=VALUE] with environment overrides of its own, e.g. "
                         f"config1+reward.contact_weight=0.6 (its run directory is named by the whole string)")
    ap.add_argument("--preset", default=None, help=f"auto (default), {', '.join(SIZE_PRESETS)}")
    ap.add_argument("--env", default=None, help=f"biped (default), toy (a small test environment) or a "
                                                f"registered name: {', '.join(registry.names())}")
    for flag, _, _, type_, help_, _ in FIELD_FLAGS:
        ap.add_argument(flag, type=type_, help=help_)
    ap.add_argument("--seeds", type=int, nargs="+", help="train these seeds (of every --config) as a population")
    ap.add_argument("--env-override", action="append", default=[], metavar="PATH=VALUE",
                    help="set an environment-config field by its path, e.g. reward.speed_weight=0.6 or "
                         "terrain.kind=noisy (VALUE parsed as JSON, else a string); repeatable")
    ap.add_argument("--run-dir", help="default: runs/<config>-<preset>-<UTC time>")
    ap.add_argument("--max-updates", type=int, help="stop after this many updates in all (resume continues)")
    ap.add_argument("--time-limit-s", type=float, metavar="S",
                    help="stop cleanly, with a checkpoint, before S seconds of wall time since this process started "
                         "(resume continues)")
    ap.add_argument("--resume", metavar="RUN_DIR", help="continue RUN_DIR from its latest checkpoint")
    ap.add_argument("--distributed", action="store_true", help="jax.distributed.initialize() first")
    ap.add_argument("--compile-cache", metavar="DIR",
                    help="persistent XLA compilation cache: a second run of the same setup starts without compiling")
    ap.add_argument("--list", action="store_true", help="print configurations and presets and exit")
    return ap, ap.parse_args(argv)


def build_config(args, backend: str, name: str | None = None, num_devices: int = 1):
    """TrainConfig of configuration ``name`` (default: the first --config) from the flags (pure Python).
    Raises ConfigError / ValueError on bad input."""
    from mjx_biped.ppo import configs

    preset = args.preset or "auto"
    if preset == "auto":
        preset = "gpu-human" if backend in ("gpu", "cuda", "rocm") else "cpu-smoke"
    over = {"ppo": {}, "network": {}, "run": {}}
    for flag, section, field, *_ in FIELD_FLAGS:
        if getattr(args, _dest(flag)) is not None:
            over[section][field] = getattr(args, _dest(flag))
    env_over = dict(configs.parse_env_override(x) for x in args.env_override)
    cfg = configs.make_config(name or (args.config or ["config1"])[0], preset=preset, env=args.env or "biped",
                              env_overrides=env_over, ppo_overrides=over["ppo"], network_overrides=over["network"],
                              **over["run"])
    return configs.cpu_safe_cholesky(cfg, backend, num_devices), preset


def _fixed_on_resume(args) -> list[str]:
    """The flags given that --resume cannot honour (the saved config is continued as it is)."""
    flags = list(RUN_FLAGS) + [f for f, *_, resumable in FIELD_FLAGS if not resumable]
    return [f for f in flags if getattr(args, _dest(f)) not in (None, [])]


def main(argv=None) -> int:
    t_main0 = time.perf_counter()   # where --time-limit-s counts from
    ap, args = parse_args(argv)
    from mjx_biped.ppo import configs

    if args.list:
        for name, (_, over, desc) in configs.CONFIGS.items():
            print(f"{name:14s} {desc}  env overrides: {over}")
        print(f"{'NAME+PATH=VALUE':14s} a variant: configuration NAME with environment overrides of its own, e.g. "
              f"config1+reward.contact_weight=0.6")
        for name, kw in configs.SIZE_PRESETS.items():
            env_kw = configs.SIZE_PRESET_ENV.get(name)
            print(f"--preset {name:10s} {kw}" + (f"  env overrides: {env_kw}" if env_kw else ""))
        return 0

    import jax
    if args.distributed:
        jax.distributed.initialize()
    from mjx_biped.ppo import checkpoint as ckpt_lib, population, runlog, trainer
    from mjx_biped.ppo.time_budget import TimeBudget

    try:
        if args.compile_cache:   # before anything compiles
            from mjx_biped import compile_cache
            compile_cache.enable(args.compile_cache)
        if args.resume:
            given = _fixed_on_resume(args)
            if given:
                raise configs.ConfigError(f"--resume continues the saved config; these flags cannot change it: "
                                          f"{' '.join(given)}")
            run_dir = Path(args.resume)
            dirs = population.read(run_dir) or [run_dir]
            for d in dirs:
                if population.is_stopped(d):
                    print(f"{d}: stopped for non-finite values ({population.STOPPED_FILE}); not resumed")
            cfgs = [configs.TrainConfig.from_dict(runlog.read_config(d)) for d in dirs if not population.is_stopped(d)]
            if args.log_every is not None:
                cfgs = [dataclasses.replace(c, log_every_updates=args.log_every) for c in cfgs]
            preset = "resumed"
        else:
            names = args.config or ["config1"]
            cfgs, preset = [], None
            for name in dict.fromkeys(names):
                c, preset = build_config(args, jax.default_backend(), name, len(jax.devices()))
                cfgs.append(c)
            if args.seeds and args.seed is not None:
                raise configs.ConfigError("give --seed or --seeds, not both")
            if args.seeds:
                if len(set(args.seeds)) != len(args.seeds):
                    raise configs.ConfigError(f"--seeds {args.seeds} repeat a seed")
                cfgs = [dataclasses.replace(c, seed=s) for c in cfgs for s in args.seeds]
            stamp = f"{datetime.datetime.now(datetime.timezone.utc):%Y%m%dT%H%M%SZ}"
            run_dir = Path(args.run_dir) if args.run_dir else Path("runs") / (
                f"{configs.dir_name(cfgs[0].name) if len(names) == 1 else 'population'}-{preset}-{stamp}")
        for c in cfgs:
            configs.validate(c, len(jax.devices()))
        member_dirs = [population.member_dir(run_dir, c) for c in cfgs]
        if len(set(member_dirs)) < len(member_dirs):
            raise configs.ConfigError(f"two members would share a directory of {[str(d) for d in member_dirs]}: "
                                      f"their names differ only in brackets against parentheses")
        ckpt_lib.check_path(run_dir)   # member directories below it are bracket-free (configs.dir_name)
        if args.max_updates is not None and args.max_updates < 1:
            raise configs.ConfigError("--max-updates must be >= 1")
        try:
            budget = TimeBudget(args.time_limit_s, start_s=t_main0) if args.time_limit_s is not None else None
        except ValueError as e:
            raise configs.ConfigError(f"--time-limit-s {args.time_limit_s:g}: expected a positive, finite number "
                                      f"of seconds") from e
    except (configs.ConfigError, ValueError, FileNotFoundError) as e:
        print(f"train.py: error: {e}", file=sys.stderr)
        return 2
    # one configuration at one seed is a single run (run_dir is its directory); anything else a population
    is_population = len(cfgs) > 1 or population.read(run_dir) is not None
    groups = population.groups(cfgs) if is_population else [cfgs]
    if is_population and not args.resume:
        population.record(run_dir, cfgs)
        for c in cfgs:   # every member's config now: a resume after a time limit starts the programs not yet run
            runlog.write_config(population.member_dir(run_dir, c), c)

    from mjx_biped.ppo.curves import plot_curves
    if preset == "cpu-smoke" and cfgs[0].env == "biped":
        print("note: --preset cpu-smoke checks the pipeline in a few minutes and does not learn to walk; "
              "--preset cpu trains a walking policy on a CPU (about an hour on 2 cores), a GPU's default preset "
              "in minutes")
    print("compiling the training update (the first progress line comes after it)", flush=True)
    done = []
    for k, group in enumerate(groups):
        cfg = group[0]
        p = cfg.ppo
        for name in dict.fromkeys(c.name for c in group):
            c = next(c for c in group if c.name == name)
            print(f"{name} ({configs.describe(name)}), preset {preset}, env {c.env} {c.env_overrides}")
        print(f"{p.num_envs} envs x {p.unroll_length} steps = {p.samples_per_update} samples/update, "
              f"{p.num_updates} updates for {p.total_env_steps:,} steps; minibatch {p.minibatch_size} "
              f"({p.samples_per_update // p.minibatch_size} per epoch x {p.num_epochs} epochs); "
              f"devices {[str(d) for d in jax.devices()]}; run dir {run_dir}"
              + (f"; population program {k + 1} of {len(groups)}: {len(group)} members "
                 f"{[population.member_name(c) for c in group]}" if is_population else ""))
        # a program of one member trains as a single run, in its member directory
        where = population.member_dir(run_dir, cfg) if is_population and len(group) == 1 else run_dir
        member_dirs = [population.member_dir(run_dir, c) for c in group] if is_population else [run_dir]
        # a population's program stopped by a time limit before it started has no checkpoint: it starts afresh
        resume = bool(args.resume) and (not is_population or any(
            ckpt_lib.latest_step(d / "checkpoints") is not None for d in member_dirs))
        try:
            trainer.train(group if len(group) > 1 else cfg, where, resume=resume, num_updates=args.max_updates,
                          time_budget=budget)
        except (configs.ConfigError, FileNotFoundError) as e:
            print(f"train.py: error: {e}", file=sys.stderr)
            return 2
        except trainer.NonFiniteError as e:
            print(f"train.py: stopped: {e}", file=sys.stderr)
            return 1
        except trainer.Interrupted as e:
            print(f"train.py: interrupted: {e}", file=sys.stderr)
            return 130
        except trainer.TimeLimitReached as e:
            trained = [d for d in done + member_dirs if (d / "metrics.csv").is_file()]
            print(f"train.py: {e}")
            if trained:
                print("training curves so far: " + "; ".join(str(plot_curves(d)) for d in trained))
            print(f"continue with: python train.py --resume {run_dir} --time-limit-s S")
            return 0
        done += member_dirs
    print("done: " + "; ".join(f"{d} (training curve {plot_curves(d)})" for d in done))
    export = (f"{run_dir} OUT_DIR   (each member's small policy-only checkpoint in OUT_DIR/<name>/seed<k>)"
              if is_population else f"{done[0]} assets/checkpoints/NAME   (a small policy-only checkpoint)")
    print(f"next: python -m mjx_biped.ppo.policy export {export}, then python eval.py --checkpoint {done[0]} "
          f"--demos walk   (the walk test with imitation)")
    if preset == "cpu-smoke" and cfgs[0].env == "biped":
        print("note: a cpu-smoke policy does not walk (use --preset cpu on a CPU)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
