"""How do policies fall on the noisy planes? Termination cause, time and place, and the gait before it.

    python scripts/noisy_fall_probe.py CKPT [CKPT ...] [--plane NP0] [--resolution-m 0.5] [--amplitude-m 0.07]
                                       [--speeds-mps 0.8 1.2 1.6] [--trials 4] [--duration-s 20]

Rolls each policy (deterministic) on one noisy plane of the Table-1 grid (the evaluation's environment: the
per-sphere ground planes) at each commanded speed, ``--trials`` episodes each (different RSI phases), and prints
per policy: the fraction that fell before 10 m; per fall, which termination criterion fired (|pitch| above its
limit, torso too low or too high above the terrain under it; ``mjx_biped.env.rewards.terminated``) and where;
and, over the steps before the falls and over all steps, the mean stance-knee angle and torso pitch (deg; knee
flexion -, pitch + = leaning back), to set the falls beside the gait; the fraction of those stance steps whose
knee action asks for the knee's full torque (|action| >= 0.99: is a buckling knee at its actuator's limit?); and,
per commanded speed, the swing foot's
lift: the lowest contact sphere of the higher foot above that of the lower foot (cm; with ``--amplitude-m 0`` the
noisy plane is the flat floor, so this is the gait's foot clearance), its 95th percentile over the steps after
``--warmup-s`` and before any fall (the peak of a swing) and its median over the steps where it exceeds 1 cm
(mid-swing), beside the same measures of the reference gait itself (its joint angles over one cycle with the torso
upright, forward kinematics in MuJoCo C). A diagnostic, not a test.

``--without-high-rule`` rolls every trial a second time with the "torso too high above the terrain under it"
rule switched off (the upper limit of ``reward.terminate_height_range_m`` raised to 100 m; the evaluation keeps
the rule) and reports, for the trials the rule ended, what they did next: reached 10 m, fell by another rule,
or neither within the duration, and the torso's height above the terrain under it when the rule fired. The same
seeds give the same trials, identical up to that step, so the comparison is per trial.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

from mjx_biped import config_tree, model as model_lib, terrain as terrain_lib
from mjx_biped.env.biped import BipedEnv
from mjx_biped.env.rewards import TERMINATION_CAUSES
from mjx_biped.eval import policy as pol_lib, suite
from mjx_biped.ppo import rollout as rollout_lib

GOAL_M = 10.0
KNEES = (2, 5)          # right / left knee among the seven joints of model.JOINT_NAMES


def rollout(policy, env, speeds, terrain_id, amplitude_m, n_steps, seed=0):
    """Per step [n_steps, B]: x, height, pitch, terminated, termination cause (``rewards.TERMINATION_CAUSES``),
    knee angles [.., 2], foot forces [.., 2], each foot's lowest contact-sphere height [.., 2] (m, world z),
    the knees' policy actions [.., 2] (clipped to [-1, 1]: the fraction of the knee's max torque asked for)."""
    actuated = list(model_lib.actuated_joints(env.config.torso_actuation))
    knee_act = [actuated.index(k) for k in KNEES]
    B = len(speeds)
    keys = jax.random.split(jax.random.PRNGKey(seed), B)
    state = jax.vmap(lambda k, s: env.reset(k, speed_mps=s, terrain_id=terrain_id,
                                            terrain_amplitude_m=amplitude_m))(keys, jnp.asarray(speeds))
    act = policy.act_fn()

    @jax.jit
    def run(state, carry):
        def body(sc, _):
            st, c = sc
            c, a = act(policy.normalizer, policy.params, c, st, jnp.zeros(B))
            nst = jax.vmap(env.step)(st, a)
            nst = rollout_lib.tree_where(st.done, st, nst)            # a finished trial stays as it ended
            q = nst.pipeline_state.qpos[:, model_lib.QPOS_JOINTS]
            m = nst.metrics
            sphere_z = nst.pipeline_state.geom_xpos[:, env.index.foot_geoms, 2]      # [B, 2 feet, 4 spheres]
            out = (m["x_m"], m["height_m"], m["pitch_rad"], m["terminated"], nst.info["termination_cause"],
                   q[:, list(KNEES)], jnp.stack([m["force_right_n"], m["force_left_n"]], -1), sphere_z.min(-1),
                   jnp.clip(a[:, knee_act], -1.0, 1.0))
            return (nst, c), out
        return jax.lax.scan(body, (state, carry), None, length=n_steps)[1]
    return [np.asarray(x) for x in run(state, policy.nets.initial_carry(B))]


HIGH = TERMINATION_CAUSES.index("high")


def fall_and_goal(x, term):
    """(step of the first termination per trial, -1 if none ``[B]``; reached 10 m before any termination ``[B]``)
    from ``x [n, B]`` and ``terminated [n, B]``."""
    fell_at = np.where(term.any(0), term.argmax(0), -1)
    reached = (x >= GOAL_M).any(0) & ((fell_at < 0) | (np.argmax(x >= GOAL_M, 0) < fell_at))
    return fell_at, reached


def lift_summary(lift_cm) -> str:
    """Peak (95th percentile) / mid-swing (median where above 1 cm) of a swing-foot lift series (cm)."""
    v = np.asarray(lift_cm).ravel()
    swing = v[v > 1.0]
    return (f"{np.percentile(v, 95) if v.size else float('nan'):.1f} / "
            f"{np.median(swing) if swing.size else float('nan'):.1f}")


def reference_lift_cm(env, speed_mps, n_phases=400):
    """The swing-foot lift (cm) of the reference at ``speed_mps`` over one cycle: its six leg angles with the
    torso upright, by forward kinematics in MuJoCo C. ``[n_phases]``."""
    import mujoco
    d = mujoco.MjData(env.mj_model)
    legs = np.arange(model_lib.QPOS_JOINTS.start, model_lib.QPOS_JOINTS.stop)[model_lib.LEG_JOINTS]
    out = []
    for q6 in env.reference_angles(speed_mps, np.linspace(0.0, 1.0, n_phases, endpoint=False)):
        d.qpos[:] = 0.0
        d.qpos[1] = 1.5                       # clear of the floor: only the feet's relative height matters
        d.qpos[legs] = q6
        mujoco.mj_kinematics(env.mj_model, d)
        z = d.geom_xpos[env.index.foot_geoms, 2].min(-1)
        out.append(100 * abs(z[0] - z[1]))
    return np.asarray(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--plane", default="NP0")
    ap.add_argument("--resolution-m", type=float, default=0.5)
    ap.add_argument("--amplitude-m", type=float, default=0.07)
    ap.add_argument("--speeds-mps", type=float, nargs="+", default=[0.8, 1.2, 1.6])
    ap.add_argument("--trials", type=int, default=4)
    ap.add_argument("--duration-s", type=float, default=20.0)
    ap.add_argument("--warmup-s", type=float, default=2.0)
    ap.add_argument("--without-high-rule", action="store_true",
                    help="also roll each trial with the torso-too-high termination off and compare (see above)")
    args = ap.parse_args(argv)
    speeds = np.repeat(np.asarray(args.speeds_mps, np.float32), args.trials)
    tid = terrain_lib.terrain_id(args.plane, args.resolution_m)
    for ckpt in args.checkpoints:
        pol = pol_lib.load(ckpt)
        cfg = suite.demo_env_config(pol, "noisy")
        env = BipedEnv(cfg)
        n = int(round(args.duration_s / env.dt))
        x, height, pitch, term, cause, knee, force, foot_z, knee_a = rollout(pol, env, speeds, tid,
                                                                             args.amplitude_m, n)
        fell_at, reached = fall_and_goal(x, term)
        print(f"{pol.label}: {args.plane} gamma {args.resolution_m} m, amplitude {100 * args.amplitude_m:.0f} cm, "
              f"{len(speeds)} trials")
        fell = (fell_at >= 0) & ~reached
        codes = cause[fell_at[fell], np.flatnonzero(fell)]
        causes = {c: int((codes == k).sum()) for k, c in enumerate(TERMINATION_CAUSES) if k > 0}
        print(f"  reached 10 m {reached.mean():.2f}; fell {fell.mean():.2f} ({causes}); "
              f"fall x mean {x[fell_at[fell], np.flatnonzero(fell)].mean() if fell.any() else float('nan'):.2f} m, "
              f"fall pitch mean {np.degrees(pitch[fell_at[fell], np.flatnonzero(fell)]).mean() if fell.any() else float('nan'):+.1f} deg")
        alive = np.arange(n)[:, None] < np.where(fell_at >= 0, fell_at, n)[None, :]
        stance = force > 1.0                                           # [n, B, 2]: the foot carries load
        knee_deg = np.degrees(knee)
        stance_knee = np.where(stance & alive[..., None], knee_deg, np.nan)
        before = np.zeros_like(alive)
        for i in np.flatnonzero(fell):
            before[max(0, fell_at[i] - 50):fell_at[i], i] = True
        print(f"  stance knee mean {np.nanmean(stance_knee):+.1f} deg, torso pitch mean "
              f"{np.degrees(pitch[alive]).mean():+.1f} deg (all steps alive); in the 0.5 s before a fall: stance knee "
              f"{np.nanmean(np.where(before[..., None] & stance, knee_deg, np.nan)) if fell.any() else float('nan'):+.1f}"
              f" deg, pitch {np.degrees(pitch[before]).mean() if fell.any() else float('nan'):+.1f} deg")
        sat = np.abs(knee_a) >= 0.99                                   # [n, B, 2]: the knee at its torque limit
        print(f"  stance knee at its torque limit: {np.nanmean(np.where(stance & alive[..., None], sat, np.nan)):.3f}"
              f" of stance steps alive; in the 0.5 s before a fall "
              f"{np.nanmean(np.where(before[..., None] & stance, sat, np.nan)) if fell.any() else float('nan'):.3f}")
        by_speed = [f"{s:.1f}: {fell[speeds == s].mean():.2f} / {reached[speeds == s].mean():.2f} / "
                    f"{np.mean(x[-1, speeds == s] - x[0, speeds == s]) / (n * env.dt):.2f}" for s in args.speeds_mps]
        print(f"  by speed (m/s: fell / reached 10 m / distance over the whole duration, m/s; a fallen trial stays "
              f"where it fell): {', '.join(by_speed)}")
        lift_cm = 100 * np.abs(foot_z[..., 0] - foot_z[..., 1])                # [n, B]
        counted = alive & (np.arange(n)[:, None] >= int(round(args.warmup_s / env.dt)))
        lift = [f"{s:.1f}: {lift_summary(lift_cm[:, speeds == s][counted[:, speeds == s]])}" for s in args.speeds_mps]
        ref = [f"{s:.1f}: {lift_summary(reference_lift_cm(env, s))}" for s in args.speeds_mps]
        print(f"  swing-foot lift by speed (m/s: peak / mid-swing cm): {', '.join(lift)}; "
              f"its reference: {', '.join(ref)}")
        if args.without_high_rule:
            high = fell & (cause[np.maximum(fell_at, 0), np.arange(len(speeds))] == HIGH)
            lo = env.config.reward.terminate_height_range_m[0]
            env_off = BipedEnv(config_tree.replace(cfg, {"reward.terminate_height_range_m": (lo, 100.0)}))
            x2, _, _, term2, cause2, *_ = rollout(pol, env_off, speeds, tid, args.amplitude_m, n)
            fell2, reached2 = fall_and_goal(x2, term2)
            idx = np.flatnonzero(high)
            h_fire = height[fell_at[idx], idx]
            then_fell = idx[(fell2[idx] >= 0) & ~reached2[idx]]
            other = {c: int((cause2[fell2[then_fell], then_fell] == k).sum())
                     for k, c in enumerate(TERMINATION_CAUSES) if k > 0}
            print(f"  without the torso-too-high rule: reached 10 m {reached2.mean():.2f} of all trials (with it "
                  f"{reached.mean():.2f}); of the {idx.size} trials that rule ended, {reached2[idx].sum()} reach 10 m, "
                  f"{then_fell.size} fall by another rule ({other}); torso height "
                  f"above the terrain under it when the rule fired: median "
                  f"{np.median(h_fire) if idx.size else float('nan'):.3f} m (limit "
                  f"{env.config.reward.terminate_height_range_m[1]:.2f} m)")


if __name__ == "__main__":
    main()
