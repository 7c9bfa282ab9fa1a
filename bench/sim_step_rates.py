"""Single-environment physics step rates of the biped: PyBullet vs MuJoCo C vs MJX (on JAX's default device),
printed as a table.

Workload, the same in every simulator: the biped standing on flat ground (the ``stand_pd`` scenario: 8 foot
contacts, 1 ms steps) under the PD hold, computed from the simulator's own state every step — in Python
for PyBullet and MuJoCo C (one ``stepSimulation`` / ``mj_step`` per call, the way the authors' code and
``parity.compare`` drive them), inside the jitted ``lax.scan`` for MJX. MJX is also timed batched
(``vmap`` over environments) for its throughput; compilation is excluded and reported separately.

    python bench/sim_step_rates.py [--seconds 2] [--mjx-batch 1 64 256] [--no-mjx] [--no-bullet]
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from mjx_biped.parity import scenarios
from mjx_biped.parity.mujoco_twin import MujocoBiped


def rate_twin(sim, s, n_steps: int, repeats: int = 3) -> float:
    best = np.inf
    for _ in range(repeats):
        sim.set_state(s.qpos0, s.qvel0)
        q, v = sim.state()
        t0 = time.perf_counter()
        for _ in range(n_steps):
            sim.step(s.controller(q, v))
            q, v = sim.state()
        best = min(best, time.perf_counter() - t0)
    return n_steps / best


def rate_mjx(s, n_steps: int, batch: int, repeats: int = 3) -> tuple[float, float]:
    """(physics steps per second summed over the batch, compile seconds)."""
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    m = s.mj_model
    mx = mjx.put_model(m, impl="jax")
    d0 = jax.jit(mjx.forward)(mx, mjx.make_data(mx).replace(qpos=jnp.asarray(s.qpos0, jnp.float32)))
    pd = s.controller
    kp, kd, tgt = (jnp.asarray(x, jnp.float32) for x in (pd.kp * pd.gain, pd.kd * pd.gain, pd.target))
    lo, hi = jnp.asarray(pd.lo, jnp.float32), jnp.asarray(pd.hi, jnp.float32)

    def roll(d):
        def body(d, _):
            tau = jnp.clip(kp * (tgt - d.qpos[pd.qadr]) - kd * d.qvel[pd.dadr], lo, hi)
            return mjx.step(mx, d.replace(ctrl=tau)), None
        return jax.lax.scan(body, d, None, length=n_steps)[0].qpos

    batched = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), d0)
    fn = jax.jit(jax.vmap(roll))
    t0 = time.perf_counter()
    fn(batched).block_until_ready()
    compile_s = time.perf_counter() - t0
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(batched).block_until_ready()
        best = min(best, time.perf_counter() - t0)
    return batch * n_steps / best, compile_s


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per timing (1 ms steps)")
    ap.add_argument("--mjx-batch", type=int, nargs="+", default=[1, 64], help="MJX batch sizes")
    ap.add_argument("--no-mjx", action="store_true")
    ap.add_argument("--no-bullet", action="store_true", help="skip PyBullet (e.g. on a machine without it)")
    args = ap.parse_args(argv)
    s = scenarios.stand_pd("world")
    n = int(round(args.seconds / s.mj_model.opt.timestep))
    rows = []
    if not args.no_bullet:
        from mjx_biped.parity.bullet import BulletBiped
        with BulletBiped("world", mj_model=s.mj_model) as b:
            rows.append(("PyBullet 3.2.7 (DIRECT)", 1, rate_twin(b, s, n), None))
    rows.append(("MuJoCo C (mj_step)", 1, rate_twin(MujocoBiped("world", mj_model=s.mj_model), s, n), None))
    if not args.no_mjx:
        import jax
        dev = jax.devices()[0]
        for batch in args.mjx_batch:
            r, c = rate_mjx(s, n, batch)
            rows.append((f"MJX ({dev.platform}, {dev.device_kind})", batch, r, c))
    print(f"host: {platform.processor() or platform.machine()}, {__import__('os').cpu_count()} CPUs; "
          f"workload: standing under PD, 8 contacts, {n} steps of 1 ms")
    print(f"| {'simulator':34s} | {'batch':>5s} | {'steps/s (all envs)':>18s} | {'x real time':>11s} | {'compile s':>9s} |")
    print(f"|{'-' * 36}|{'-' * 7}|{'-' * 20}|{'-' * 13}|{'-' * 11}|")
    for name, batch, rate, comp in rows:
        print(f"| {name:34s} | {batch:5d} | {rate:18.0f} | {rate / 1000.0 / batch:11.1f} | "
              f"{'' if comp is None else f'{comp:.1f}':>9s} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
