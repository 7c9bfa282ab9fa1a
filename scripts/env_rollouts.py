"""Sanity rollouts of the environment: random actions and a reference-PD controller, every terrain, both
torso-actuation modes, 2 s each, rendered to MP4 (MuJoCo offscreen; MUJOCO_GL=egl on a GPU, osmesa on CPU).

    python scripts/env_rollouts.py [--out docs/media/env_rollouts] [--steps 200]

The reference-PD controller (``mjx_biped.parity.envloop.ReferencePD``) is a check that the model can follow
the gait, not a walking controller: a 100 Hz joint PD towards the generator's reference (torso towards
upright with the world torque), no balance feedback. Prints and writes (summary.md) how long each rollout stayed up.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from mjx_biped import model as model_lib  # noqa: E402
from mjx_biped import terrain as terrain_lib  # noqa: E402
from mjx_biped.env import BipedEnv, EnvConfig  # noqa: E402
from mjx_biped.eval.video import write_walk  # noqa: E402
from mjx_biped.parity.envloop import ReferencePD  # noqa: E402
from mjx_biped.provenance import write_run_info  # noqa: E402

CASES = {  # name -> (ramp_deg, noisy plane or None)
    "flat": (0.0, None), "ramp10": (10.0, None), "NP0": (0.0, ("NP0", 0.5, 0.05)), "NP1": (0.0, ("NP1", 0.5, 0.05)),
}


def rollouts(torso_actuation: str, terrain: str, names, steps: int, speed_mps: float):
    kw = dict(ramp_range_deg=(0.0, 0.0)) if terrain == "noisy" else {}
    env = BipedEnv(torso_actuation=torso_actuation, terrain={"kind": terrain, **kw})
    actuated = np.array(model_lib.actuated_joints(torso_actuation))
    reference_pd = ReferencePD(env)
    n = 2 * len(names)                       # each case with the PD, then with random actions
    use_pd = jnp.array([True] * len(names) + [False] * len(names))
    ramps = jnp.deg2rad(jnp.array([CASES[c][0] for c in names] * 2))
    tid = amp = None
    if terrain == "noisy":
        tid = jnp.array([terrain_lib.terrain_id(CASES[c][1][0], CASES[c][1][1]) for c in names] * 2)
        amp = jnp.array([CASES[c][1][2] for c in names] * 2)
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), n), jnp.full(n, speed_mps), ramps,
                                         None, tid, amp)

    def act(s, key, pd):
        rand = jax.random.uniform(key, (actuated.size,), minval=-1.0, maxval=1.0)
        return jnp.where(pd, reference_pd(s.obs), rand)

    @jax.jit
    def run(state, key):
        def body(carry, k):
            s, alive = carry
            s = jax.vmap(env.step)(s, jax.vmap(act)(s, jax.random.split(k, n), use_pd))
            alive = alive * (1.0 - s.metrics["terminated"])
            return (s, alive), (s.pipeline_state.qpos, alive, s.metrics["x_m"])
        return jax.lax.scan(body, (state, jnp.ones(n)), jax.random.split(key, steps))[1]

    return jax.device_get(run(state, jax.random.PRNGKey(1)))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("docs/media/env_rollouts"))
    p.add_argument("--steps", type=int, default=200, help="control steps (10 ms) per rollout")
    p.add_argument("--speed", type=float, default=1.0, help="commanded speed (m/s)")
    args = p.parse_args(argv)
    rows = []
    t0 = time.time()
    for mode in model_lib.TORSO_ACTUATIONS:
        for terrain, names in (("plane", ["flat", "ramp10"]), ("noisy", ["NP0", "NP1"])):
            qpos, alive, x = rollouts(mode, terrain, names, args.steps, args.speed)
            for i, (ctrl, name) in enumerate([("pd", c) for c in names] + [("random", c) for c in names]):
                up = int(alive[:, i].sum())
                ramp_deg, noisy = CASES[name]
                terrain_kw = (dict(plane=noisy[0], resolution_m=noisy[1], amplitude_m=noisy[2]) if noisy
                              else dict(ramp_deg=ramp_deg))
                path, frames = write_walk(args.out / f"{mode}_{ctrl}_{name}.mp4",
                                          qpos[: min(args.steps, up + 20), i], torso_actuation=mode,
                                          height=240, width=320, frame_every=2, **terrain_kw)
                rows.append((mode, ctrl, name, up, float(x[max(up - 1, 0), i]), path.name, frames))
                print(f"{mode:5s} {ctrl:6s} {name:6s} up {up * 0.01:4.2f} s of {args.steps * 0.01:.2f} s, "
                      f"x {rows[-1][4]:+.2f} m -> {path} ({frames} frames)", flush=True)
    lines = ["# Environment sanity rollouts", "", f"`python scripts/env_rollouts.py --steps {args.steps} "
             f"--speed {args.speed}`; commanded speed {args.speed} m/s, RSI start, "
             "noisy planes at resolution 0.5 m and amplitude 5 cm, ground contact "
             f"`{EnvConfig().terrain.noisy_contact}`. Case i of each terrain pair starts from the same "
             f"RSI state (flat and NP0, ramp10 and NP1); the profile is flat for x <= {terrain_lib.FLAT_UNTIL_M} m, "
             "so a noisy rollout that never passes it meets the flat floor.", "",
             "| torso actuation | controller | terrain | time up (s) | x at fall or end (m) | video |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {m} | {c} | {n} | {u * 0.01:.2f} | {xe:+.2f} | [{f}]({f}) |" for m, c, n, u, xe, f, _ in rows]
    (args.out / "summary.md").write_text("\n".join(lines) + "\n")
    write_run_info(args.out / "run.json", vars(args) | {"out": str(args.out)})
    print(f"wrote {args.out}/summary.md ({time.time() - t0:.0f} s)")


if __name__ == "__main__":
    main()
