"""Where a PPO update's network time goes, per configuration: acting and the minibatch SGD step, timed alone.

    python bench/network_step.py                                    # config1, config2, config3, gpu-paper shapes
    python bench/network_step.py --unroll-length 2 --num-envs 4096  # the shapes of another recipe
    python bench/network_step.py --configs config2 --json out.json
    python bench/network_step.py --sequence-unroll 1 16             # the LSTMs' training pass, scan unrolled or not

For each configuration, with the shapes the trainer uses (``--num-envs`` environments acting, minibatches of
``--minibatch-size`` samples; a recurrent minibatch is ``minibatch / unroll_length`` whole segments of
``unroll_length`` steps, scanned in time):
  act       : one jitted ``nets.step`` + sampling on all environments (the policy's part of a rollout step);
  sgd step  : one minibatch step as the trainer runs it on one device - the PPO loss's value and gradient
              through ``nets.sequence``, the trainer's optimizer (gradient clipping, Adam) and the KL stop's
              select over parameters and optimizer state - timed as a jitted ``lax.scan`` of ``--steps`` such
              steps on one minibatch passed in as an argument, divided by their number (per-step launch costs
              included, as in training; the trainer also gathers each minibatch from the shuffled batch);
  per update: ``unroll_length * act + epochs * samples/minibatch * sgd step``, the network time of one update
              with every epoch run (the KL stop shortens it in training).
Random observations and parameters: the timings do not depend on the values. No environment is stepped
(``bench/train_throughput.py`` times the environment and the whole trainer).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def _timed(fn, *args, repeats: int):
    import jax
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(repeats):
        out = fn(*args)
    jax.block_until_ready(out)
    return compile_s, (time.perf_counter() - t0) / repeats


def time_config(name: str, *, preset: str, obs_size: int, action_size: int, num_envs: int | None,
                unroll_length: int | None, minibatch_size: int | None, steps: int, repeats: int,
                sequence_unroll: int = 1) -> dict:
    import jax
    import jax.numpy as jnp
    import optax
    from brax.training.acme import running_statistics, specs

    from mjx_biped.ppo import configs, losses, networks, trainer

    over = {k: v for k, v in dict(num_envs=num_envs, unroll_length=unroll_length,
                                  minibatch_size=minibatch_size).items() if v is not None}
    cfg = configs.make_config(name, preset=preset, ppo_overrides=over,
                              network_overrides=dict(sequence_unroll=sequence_unroll))
    p = cfg.ppo
    nets = networks.make_actor_critic(cfg.network, obs_size, action_size)
    params = nets.init(jax.random.PRNGKey(0))
    norm = running_statistics.init_state(specs.Array((obs_size,), jnp.dtype("float32")))
    opt = trainer.make_optimizer(p)           # the trainer's: gradient clipping, Adam, injected learning rate
    opt_state = opt.init(params)
    key = jax.random.PRNGKey(1)

    # acting: one step of the policy on every environment
    obs_act = jax.random.normal(key, (p.num_envs, obs_size))
    reset_act = jnp.zeros((p.num_envs,))

    @jax.jit
    def act(params, carry, obs, k):
        carry, dp, v = nets.step(norm, params, carry, obs, reset_act)
        return carry, nets.distribution.sample_no_postprocessing(dp, k), v

    act_compile_s, act_s = _timed(act, params, nets.initial_carry(p.num_envs), obs_act, key, repeats=repeats)

    # a minibatch: [T, segs] for a recurrent network, [minibatch] transitions otherwise
    shape = (p.unroll_length, p.minibatch_size // p.unroll_length) if nets.recurrent else (p.minibatch_size,)
    ks = jax.random.split(key, 4)
    batch = losses.Batch(obs=jax.random.normal(ks[0], shape + (obs_size,)),
                         raw_action=jax.random.normal(ks[1], shape + (action_size,)),
                         log_prob=-jnp.ones(shape), advantage=jax.random.normal(ks[2], shape),
                         value_target=jax.random.normal(ks[3], shape), reset=jnp.zeros(shape))
    carry0 = nets.initial_carry(shape[1]) if nets.recurrent else ()

    @jax.jit
    def sgd_steps(params, opt_state, batch, carry0, norm):
        def body(c, k):     # as trainer._sgd_step on one device: loss, gradient, update kept by a select
            prm, st = c
            (_, m), grads = jax.value_and_grad(losses.ppo_loss, has_aux=True)(
                prm, norm, batch, carry0, k, nets=nets, clip_epsilon=p.clip_epsilon, entropy_coef=1e-3,
                vf_coef=p.vf_coef, normalize_advantage=p.normalize_advantage)
            stop = m["approx_kl"] > 1e9             # never true, computed as the trainer's KL stop is
            upd, new_st = opt.update(grads, st, prm)
            keep = lambda new, old: jnp.where(stop, old, new)
            return (jax.tree.map(keep, optax.apply_updates(prm, upd), prm), jax.tree.map(keep, new_st, st)), None
        (prm, st), _ = jax.lax.scan(body, (params, opt_state), jax.random.split(key, steps))
        return prm

    sgd_compile_s, sgd_s = _timed(sgd_steps, params, opt_state, batch, carry0, norm, repeats=repeats)
    sgd_step_s = sgd_s / steps
    n_sgd = p.num_epochs * p.samples_per_update // p.minibatch_size
    return dict(config=name, network=cfg.network.kind, lstm_size=cfg.network.lstm_size,
                sequence_unroll=sequence_unroll if nets.recurrent else None, num_envs=p.num_envs,
                unroll_length=p.unroll_length, minibatch_size=p.minibatch_size, epochs=p.num_epochs,
                sgd_steps_per_update=n_sgd, act_ms=1e3 * act_s, act_compile_s=act_compile_s,
                sgd_step_ms=1e3 * sgd_step_s, sgd_compile_s=sgd_compile_s,
                per_update_act_ms=1e3 * p.unroll_length * act_s, per_update_sgd_ms=1e3 * n_sgd * sgd_step_s)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--configs", nargs="+", default=["config1", "config2", "config3"])
    ap.add_argument("--preset", default="gpu-paper", help="train.py's size preset the shapes start from")
    ap.add_argument("--num-envs", type=int)
    ap.add_argument("--unroll-length", type=int)
    ap.add_argument("--minibatch-size", type=int)
    ap.add_argument("--sequence-unroll", type=int, nargs="+", default=[1],
                    help="the LSTM configurations' network.sequence_unroll; several: a row each")
    ap.add_argument("--steps", type=int, default=64, help="SGD steps per timed scan")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--obs-size", type=int, help="observation size (default: the biped environment's)")
    ap.add_argument("--json", help="also write the numbers to this file")
    args = ap.parse_args(argv)

    import jax
    obs_size, action_size = args.obs_size, 7
    if obs_size is None:
        from mjx_biped.ppo import configs, trainer
        env, _ = trainer.make_env(configs.make_config(args.configs[0], preset=args.preset))
        obs_size, action_size = int(env.observation_size), int(env.action_size)
    dev = jax.devices()[0]
    print(f"device: {dev.device_kind} ({jax.default_backend()}), jax {jax.__version__}; "
          f"observation {obs_size}, action {action_size}")
    from mjx_biped.ppo import configs as configs_lib
    rows = []
    for c in args.configs:
        recurrent = configs_lib.make_config(c, preset=args.preset).network.recurrent
        for u in (args.sequence_unroll if recurrent else [1]):
            rows.append(time_config(c, preset=args.preset, obs_size=obs_size, action_size=action_size,
                                    num_envs=args.num_envs, unroll_length=args.unroll_length,
                                    minibatch_size=args.minibatch_size, steps=args.steps, repeats=args.repeats,
                                    sequence_unroll=u))
    head = (f"{'config':10s}{'network':>14s}{'envs x T':>12s}{'minibatch':>10s}{'act ms':>9s}{'sgd step ms':>12s}"
            f"{'sgd/update':>11s}{'act ms/upd':>11s}{'sgd ms/upd':>11s}{'vs first':>9s}")
    print(head)
    base = rows[0]["per_update_act_ms"] + rows[0]["per_update_sgd_ms"]
    for r in rows:
        net = "mlp" if r["network"] == "mlp" else f"lstm{r['lstm_size']} u{r['sequence_unroll']}"
        tot = r["per_update_act_ms"] + r["per_update_sgd_ms"]
        print(f"{r['config']:10s}{net:>14s}{r['num_envs']:>7d} x {r['unroll_length']:<2d}{r['minibatch_size']:>10d}"
              f"{r['act_ms']:9.3f}{r['sgd_step_ms']:12.3f}{r['sgd_steps_per_update']:11d}"
              f"{r['per_update_act_ms']:11.1f}{r['per_update_sgd_ms']:11.1f}{tot / base:8.2f}x")
    print("compile s (act / sgd scan): " + ", ".join(
        f"{r['config']} {r['act_compile_s']:.1f} / {r['sgd_compile_s']:.1f}" for r in rows))
    print("act: one policy step on all environments; sgd step: loss, gradient and Adam on one minibatch, inside a "
          "scan of steps; per update: every epoch run")
    res = dict(device=dev.device_kind, backend=jax.default_backend(), jax=jax.__version__, rows=rows)
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2))
    return res


if __name__ == "__main__":
    main()
