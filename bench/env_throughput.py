"""Environment steps per second against the number of environments, beside raw ``vmap(mjx.step)``.

One environment step = one 10 ms control step = 10 physics steps + reference (generator network), rewards and
observation. The ceiling ("raw") is ``vmap`` of a ``lax.scan`` of 10 ``mjx.step`` of the same model with
constant controls, so the ratio env/raw is the overhead of everything but the physics.

    python bench/env_throughput.py                       # CPU-sized defaults
    python bench/env_throughput.py --num-envs 1024 8192 32768 --steps 50 --terrain plane
    python bench/env_throughput.py --terrain plane noisy --noisy-contact planes hfield   # the contact models
    python bench/env_throughput.py --solver-loop while fixed        # MJX's solver loop against a fixed trip count
    python bench/env_throughput.py --cholesky xla unrolled          # MJX's Cholesky solves against unrolled ones
    python bench/env_throughput.py --linesearch scan while          # MJX's line-search scan against a while_loop
    python bench/env_throughput.py --no-raw --trace /tmp/trace      # env rate only, plus a profiler trace per row
    python bench/env_throughput.py --policy assets/archive/h100_gpu_paper/config1 --no-raw   # a trained policy acts

Prints a table: num_envs, env steps/s, raw steps/s (both in 10 ms control steps), ratio, and the raw rate in
1 ms physics steps, and the milliseconds per control step of the environment. Timings exclude compilation; each
row runs ``--steps`` control steps inside one jitted ``lax.scan`` after a warm-up call. Actions are
``0.1 N(0, 1)`` noise, or with ``--policy CKPT`` the checkpoint's deterministic actions computed inside the scan
(as the evaluation's rollout does; the robots then walk instead of falling). ``--trace DIR`` records one more
environment rollout per row with ``jax.profiler.trace`` (TensorBoard/XProf format) into
``DIR/<terrain>_<loop>_<cholesky>_<linesearch>_<num_envs>``; ``XLA_FLAGS`` in the environment is printed in the
header.
"""

from __future__ import annotations

import argparse
import os
import time

import jax
import jax.numpy as jnp
from mujoco import mjx

from mjx_biped import mjx_solver
from mjx_biped.env import BipedEnv


def _time(fn, *args, repeats: int = 2) -> float:
    jax.block_until_ready(fn(*args))  # compile + warm up
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return best


def bench(num_envs: int, steps: int, terrain: str, torso_actuation: str,
          noisy_contact: str = "planes", solver_loop: str = "while", raw: bool = True,
          trace_dir: str | None = None, cholesky: str = "xla", linesearch: str = "scan",
          policy=None) -> tuple[float, float]:
    """(env, raw) control steps per second; raw is NaN with ``raw=False``. ``policy``: an
    ``mjx_biped.eval.policy.Policy`` choosing the environment's actions (the raw rollout keeps the noise)."""
    env = BipedEnv(torso_actuation=torso_actuation,
                   terrain={"kind": terrain, "noisy_contact": noisy_contact},
                   solver={"loop": solver_loop, "cholesky": cholesky, "linesearch": linesearch})
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), num_envs))
    actions = 0.1 * jax.random.normal(jax.random.PRNGKey(1), (steps, num_envs, env.action_size))

    @jax.jit
    def env_rollout(state, actions):
        def body(s, a):
            s = jax.vmap(env.step)(s, a)
            return s, s.reward
        return jax.lax.scan(body, state, actions)[1]

    if policy is not None:
        from mjx_biped.eval.rollout import policy_scan

        @jax.jit
        def env_rollout(state, actions, params=policy.params, norm=policy.normalizer):
            run = policy_scan(env, policy, actions.shape[0], lambda s: s.reward)
            return run(params, norm, state, policy.nets.initial_carry(num_envs),
                       jnp.ones((num_envs,), jnp.float32))[1]

    m = env.mx
    n_sub = env.config.n_substeps

    @jax.jit
    def raw_rollout(data, actions):
        def ctrl_step(d, a):
            def sub(d, _):
                return mjx.step(m, d), None
            d = d.replace(ctrl=a * env._max_torque)
            with mjx_solver.patched(solver_loop, cholesky, m.opt.iterations, linesearch):
                return jax.lax.scan(sub, d, None, length=n_sub)[0], None
        return jax.lax.scan(lambda d, a: jax.vmap(ctrl_step)(d, a), data, actions)[0].qpos

    t_env = _time(env_rollout, state, actions)
    if trace_dir:
        with jax.profiler.trace(trace_dir):
            jax.block_until_ready(env_rollout(state, actions))
    t_raw = _time(raw_rollout, state.pipeline_state, actions) if raw else float("nan")
    return num_envs * steps / t_env, num_envs * steps / t_raw


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--num-envs", type=int, nargs="+", default=[4, 32, 128])
    p.add_argument("--steps", type=int, default=20, help="control steps (10 ms each) per timed rollout")
    p.add_argument("--terrain", nargs="+", default=["plane"], choices=["plane", "noisy"])
    p.add_argument("--noisy-contact", nargs="+", default=["planes"], choices=["planes", "hfield"],
                   help="contact models of the noisy terrain to time (EnvConfig.terrain.noisy_contact)")
    p.add_argument("--solver-loop", nargs="+", default=["while"], choices=mjx_solver.LOOPS,
                   help="MJX solver loops to time (EnvConfig.solver.loop, mjx_biped.mjx_solver)")
    p.add_argument("--cholesky", nargs="+", default=["xla"], choices=mjx_solver.CHOLESKY,
                   help="Cholesky solves to time (EnvConfig.solver.cholesky, mjx_biped.mjx_solver)")
    p.add_argument("--linesearch", nargs="+", default=["scan"], choices=mjx_solver.LINESEARCH,
                   help="line-search loops to time (EnvConfig.solver.linesearch, mjx_biped.mjx_solver)")
    p.add_argument("--torso-actuation", default="world", choices=["world", "none"])
    p.add_argument("--no-raw", action="store_true", help="time the environment only (half the compilations)")
    p.add_argument("--trace", metavar="DIR", help="also record a profiler trace of one rollout per row")
    p.add_argument("--policy", metavar="CKPT", help="a checkpoint whose deterministic actions drive the "
                   "environment (default: 0.1 N(0, 1) noise)")
    a = p.parse_args()
    policy = None
    if a.policy:
        from mjx_biped.eval import policy as policy_lib
        policy = policy_lib.load(a.policy)
        if policy.torso_actuation != a.torso_actuation:
            p.error(f"--policy {a.policy} was trained with torso_actuation={policy.torso_actuation!r}, "
                    f"not --torso-actuation {a.torso_actuation}")
    print(f"device: {jax.devices()[0].device_kind} ({jax.default_backend()}), "
          f"torso_actuation={a.torso_actuation}, {a.steps} control steps x 10 physics steps, "
          f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}, actions: {policy.label if policy else '0.1 N(0, 1)'}")
    print("raw = mjx.step of the environment's model as built (noisy planes: the planes unposed, i.e. flat)")
    print(f"{'terrain':>14} {'loop':>6} {'cholesky':>9} {'lsearch':>7} {'num_envs':>9} {'env steps/s':>13} "
          f"{'raw steps/s':>13} {'ratio':>7} {'raw physics steps/s':>20} {'env ms/step':>12}")
    n_sub = 10
    cases = [(t, c, lp, ch, ls) for t in a.terrain for c in (a.noisy_contact if t == "noisy" else ["-"])
             for lp in a.solver_loop for ch in a.cholesky for ls in a.linesearch]
    for n in a.num_envs:
        for terrain, contact, loop, chol, ls in cases:
            name = terrain if terrain == "plane" else f"noisy/{contact}"
            trace = os.path.join(a.trace, f"{name.replace('/', '_')}_{loop}_{chol}_{ls}_{n}") if a.trace else None
            env_sps, raw_sps = bench(n, a.steps, terrain, a.torso_actuation,
                                     contact if terrain == "noisy" else "planes", loop, not a.no_raw, trace, chol, ls,
                                     policy)
            print(f"{name:>14} {loop:>6} {chol:>9} {ls:>7} {n:>9d} {env_sps:>13.0f} {raw_sps:>13.0f} "
                  f"{env_sps / raw_sps:>7.2f} {raw_sps * n_sub:>20.0f} {1e3 * n / env_sps:>12.2f}", flush=True)


if __name__ == "__main__":
    main()
