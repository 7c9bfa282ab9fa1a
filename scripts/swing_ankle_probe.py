"""Does the contact term pay a policy for holding its ankles off the reference, in swing or in double support?

    python scripts/swing_ankle_probe.py CHECKPOINT [--speed-mps 1.2] [--steps 400] [--warmup-steps 100]

Rolls the policy (deterministic) on flat ground at a constant command, then, for every step after the warm-up
in which one foot's centre of mass is >= 2 cm above the other's (that foot is "swing"), recomputes with MuJoCo C
kinematics the swing foot's clearance with its ankle set to the reference angle, and prints per swing step
(means): the ankle's deviation from the reference (deg, + dorsiflexed), the contact term's swing-clearance part
with the policy's ankle minus with the reference ankle (what the deviation earns), and the ankle position
imitation term's loss (what it costs); then the swing foot's height (centre of mass) above the stance foot's,
the policy's and that of the same pose with all six leg joints at the reference angles (mean and 90th
percentile over the swing steps): whether the policy lifts its swing foot less than the reference would.

Double support (both feet with a sphere penetrating the ground, the env's "active" contact point): the contact
term's double-support part, sigma(gain (c_R + c_L - 4)) times the contact weight, with the policy's ankles and with
both ankles set to the reference angles - each foot kept resting on its lowest sphere at the policy's
penetration depth, its other spheres active if they then penetrate - beside the ankle position term's gain from
the same change, and how often the policy has all 8 spheres down. Kinematics only: what the counts would be, not
what the dynamics would make of that pose; double support is told by penetration, not by the env's 10 N force
threshold, and the ground is the flat floor at z = 0 (the roll-out's terrain). The terms are the environment's
(``mjx_biped.env.rewards``), with the weights of the policy's training configuration, without the
imitation-decay factors (1 -+ alpha p) of the decay ablations.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from mjx_biped import model as model_lib
from mjx_biped.env.biped import BipedEnv
from mjx_biped.env.config import EnvConfig
from mjx_biped.eval import policy as pol_lib

SWING_MARGIN_M = 0.02
ANKLES = ((0, 3), (1, 6))   # (foot index, its ankle's index among the seven joints of model.JOINT_NAMES)


def rollout(policy, env, speed_mps, steps):
    """qpos [steps, nq] and the reference leg angles [steps, 6] (rad) after each control step."""
    state = jax.vmap(lambda k: env.reset(k, speed_mps=speed_mps, ramp_rad=0.0))(jax.random.split(
        jax.random.PRNGKey(0), 1))
    act, step = jax.jit(policy.act_fn()), jax.jit(jax.vmap(env.step))
    carry = policy.nets.initial_carry(1)
    qpos, q_ref = [], []
    for _ in range(steps):
        carry, a = act(policy.normalizer, policy.params, carry, state, jnp.zeros(1))
        state = step(state, a)
        qpos.append(np.asarray(state.pipeline_state.qpos[0]))
        q_ref.append(np.asarray(env.reference_angles(state.info["speed_cmd_mps"][0], state.info["phase"][0])))
    return np.array(qpos), np.array(q_ref)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--speed-mps", type=float, default=1.2)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--warmup-steps", type=int, default=100)
    args = ap.parse_args(argv)
    policy = pol_lib.load(args.checkpoint)
    cfg = EnvConfig.build(policy.env_overrides)
    rc = cfg.reward
    qpos_t, ref_t = rollout(policy, BipedEnv(cfg), args.speed_mps, args.steps)

    m = model_lib.load_model(cfg.torso_actuation)
    d = mujoco.MjData(m)
    feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in model_lib.FOOT_BODIES]

    spheres = np.array([[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in foot]
                        for foot in model_lib.FOOT_CONTACT_GEOMS])                    # [2 feet, 4]

    def pose(qpos):
        d.qpos[:] = qpos
        mujoco.mj_kinematics(m, d)
        return d

    def sphere_bottoms_m(qpos):
        return pose(qpos).geom_xpos[spheres][..., 2] - model_lib.CONTACT_SPHERE_RADIUS_M  # [2, 4]

    def double_support_part(n_active):
        return rc.contact_weight / (1.0 + np.exp(-rc.double_support_gain * (n_active - 4.0)))

    def clearance_m(qpos):
        return np.array([pose(qpos).xipos[f][2] for f in feet])

    def swing_part(c):
        return 0.5 / (1.0 + np.exp(rc.swing_clearance_gain * abs(c - rc.swing_clearance_m)))

    def ankle_term(err_r, err_l):
        return rc.imitation_pos_weights[2] * np.exp(-rc.imitation_pos_exp_scale * np.hypot(err_r, err_l))

    rows = []
    for qpos, q_ref in zip(qpos_t[args.warmup_steps:], ref_t[args.warmup_steps:]):
        err = q_ref - qpos[model_lib.QPOS_JOINTS][1:]           # reference minus actual, gait order
        c = clearance_m(qpos)
        for foot, j in ANKLES:
            if c[foot] < c[1 - foot] + SWING_MARGIN_M:
                continue
            at_ref = qpos.copy()
            at_ref[model_lib.QPOS_JOINTS.start + j] = q_ref[j - 1]
            err_at_ref = err.copy()
            err_at_ref[j - 1] = 0.0
            legs_at_ref = qpos.copy()
            legs_at_ref[model_lib.QPOS_JOINTS.start + 1:model_lib.QPOS_JOINTS.stop] = q_ref
            c_ref = clearance_m(legs_at_ref)
            rows.append((-np.degrees(err[j - 1]), swing_part(c[foot]) - swing_part(clearance_m(at_ref)[foot]),
                         ankle_term(err[2], err[5]) - ankle_term(err_at_ref[2], err_at_ref[5]),
                         c[foot] - c[1 - foot], c_ref[foot] - c_ref[1 - foot]))
    ds = []
    for qpos, q_ref in zip(qpos_t[args.warmup_steps:], ref_t[args.warmup_steps:]):
        z = sphere_bottoms_m(qpos)
        if not (z < 0).any(axis=1).all():
            continue
        at_ref = qpos.copy()
        for _, j in ANKLES:
            at_ref[model_lib.QPOS_JOINTS.start + j] = q_ref[j - 1]
        z_ref = sphere_bottoms_m(at_ref)
        z_ref += (z.min(axis=1) - z_ref.min(axis=1))[:, None]       # each foot on its lowest sphere, same depth
        err = q_ref - qpos[model_lib.QPOS_JOINTS][1:]
        n, n_ref = int((z < 0).sum()), int((z_ref < 0).sum())
        ds.append((n, n_ref, double_support_part(n), double_support_part(n_ref),
                   ankle_term(0.0, 0.0) - ankle_term(err[2], err[5])))
    if not rows:
        raise SystemExit(f"no swing step found in {args.steps} steps: the policy did not walk")
    r = np.array(rows)
    print(f"{args.checkpoint}: {len(r)} swing-foot steps at {args.speed_mps} m/s")
    print(f"  swing ankle minus reference: {r[:, 0].mean():+.1f} deg (mean), {np.abs(r[:, 0]).mean():.1f} deg (mean abs)")
    print(f"  swing-clearance reward earned by the deviation: {r[:, 1].mean():+.4f} per step")
    print(f"  ankle position term lost to it:                 {r[:, 2].mean():+.4f} per step")
    cm = lambda x: f"{100 * x.mean():.1f} cm (mean), {100 * np.percentile(x, 90):.1f} cm (90th percentile)"
    print(f"  swing foot above the stance foot, policy:        {cm(r[:, 3])}")
    print(f"  the same with the leg joints at the reference:   {cm(r[:, 4])}")
    if ds:
        q = np.array(ds)
        print(f"{len(q)} double-support steps (both feet with an active sphere):")
        print(f"  active spheres, policy / ankles at the reference: {q[:, 0].mean():.2f} / {q[:, 1].mean():.2f} "
              f"(all 8 down: {np.mean(q[:, 0] == 8):.0%} / {np.mean(q[:, 1] == 8):.0%} of these steps)")
        print(f"  double-support reward, policy / ankles at the reference: {q[:, 2].mean():.4f} / "
              f"{q[:, 3].mean():.4f} per step: the ankles' deviation earns {q[:, 2].mean() - q[:, 3].mean():+.4f}")
        print(f"  ankle position term lost to it:                          {-q[:, 4].mean():+.4f} per step")


if __name__ == "__main__":
    main()
