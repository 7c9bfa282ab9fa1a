"""``python -m mjx_biped.parity --out DIR``: the PyBullet / MuJoCo C / MJX cross-check report.

Writes DIR/summary.json (every comparison: max / final / RMS error per quantity, time to divergence,
contact timing), DIR/<scenario>.png (quantities, differences, contact timelines) and DIR/<scenario>.npz
(the traces). ``--no-mjx`` skips MJX (minutes of compilation on CPU), ``--no-env`` the closed loop through
the environment.
"""

import argparse
import sys
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mjx_biped.parity", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="output directory (created)")
    ap.add_argument("--no-mjx", action="store_true", help="MuJoCo C and PyBullet only")
    ap.add_argument("--no-env", action="store_true", help="skip the closed loop through the environment")
    ap.add_argument("--env-speeds", type=float, nargs="+", default=[0.6, 1.2], metavar="MPS",
                    help="commanded speeds of the environment episodes (m/s)")
    ap.add_argument("--solref-sweep", type=float, nargs="*", default=None, metavar="S",
                    help="also rerun the contact scenarios (MuJoCo C vs PyBullet) with the foot spheres' solref time "
                         "constant set to each value (default list 0.005 0.01 0.02 s when given without values)")
    ap.add_argument("--transfer", action="store_true",
                    help="also run the policy-transfer grid (flat and ramps, MJX vs PyBullet), with --policy or "
                         "else the scripted ReferencePD policy")
    ap.add_argument("--policy", default=None, metavar="CHECKPOINT",
                    help="trained checkpoint for the transfer grid (eval.policy.load); 'untrained' for a freshly "
                         "initialised Configuration 1 network (pipeline check only)")
    ap.add_argument("--transfer-trials", type=int, default=1)
    ap.add_argument("--transfer-episode-s", type=float, default=10.0)
    ap.add_argument("--transfer-speeds", type=float, nargs="+", default=[0.5, 1.0, 1.5], metavar="MPS")
    ap.add_argument("--transfer-ramps", type=float, nargs="+", default=[-5.0, 0.0, 5.0], metavar="DEG")
    ap.add_argument("--transfer-imitation", action="store_true",
                    help="also run the joints demo (flat, 0.6 / 1.2 / 1.8 m/s, 3 trials, 8 s) in MJX and PyBullet: the "
                         "policy's imitation RMSE against the reference in each; needs --policy")
    ap.add_argument("--transfer-noisy", action="store_true",
                    help="also run the noisy-plane transfer grid (the evaluation's noisy ground in MJX vs a PyBullet "
                         "height field of the same profile); needs --policy")
    ap.add_argument("--noisy-planes", nargs="+", default=["NP0", "NP1"], metavar="NAME")
    ap.add_argument("--noisy-resolutions", type=float, nargs="+", default=[0.5, 1.0], metavar="M")
    ap.add_argument("--noisy-amplitudes", type=float, nargs="+", default=[0.0, 0.02, 0.04, 0.07, 0.10], metavar="M",
                    help="noise amplitudes (m); 0 (flat ground, in PyBullet as a height field) is the control")
    ap.add_argument("--noisy-speeds", type=float, nargs="+", default=[0.8, 1.2, 1.6], metavar="MPS")
    ap.add_argument("--raw-height-field", action="store_true",
                    help="PyBullet's height field without its internal-edge correction (edge normals kept)")
    args = ap.parse_args(argv)
    if (args.transfer_noisy or args.transfer_imitation) and args.policy is None:
        ap.error("--transfer-noisy and --transfer-imitation need --policy CHECKPOINT (the scripted ReferencePD "
                 "falls at once)")
    from mjx_biped.parity.run import run_all
    t0 = time.perf_counter()
    sweep = () if args.solref_sweep is None else (tuple(args.solref_sweep) or (0.005, 0.01, 0.02))
    run_all(args.out, use_mjx=not args.no_mjx, use_env=not args.no_env, env_speeds_mps=tuple(args.env_speeds),
            solref_timeconsts_s=sweep)
    if args.transfer or args.transfer_imitation or args.transfer_noisy:
        import json
        from pathlib import Path

        from mjx_biped.parity import envloop, transfer
        out = Path(args.out)
        pol = None
        if args.policy is not None:
            from mjx_biped.eval import policy as eval_policy
            pol = eval_policy.untrained("config1") if args.policy == "untrained" else eval_policy.load(args.policy)
            policy = transfer.CheckpointPolicy(pol)
    if args.transfer:
        if pol is None:
            from mjx_biped.env import BipedEnv
            env = BipedEnv(torso_actuation="world", reward_preset="authors")
            scripted, label = envloop.ReferencePD(env), "scripted ReferencePD (not a trained policy)"
        else:
            env, scripted, label = transfer.env_for(pol), policy, pol.label
        rows = transfer.transfer_grid(env, scripted, args.transfer_speeds, args.transfer_ramps,
                                      trials=args.transfer_trials, episode_s=args.transfer_episode_s)
        (out / "transfer.json").write_text(json.dumps({"policy": label, "rows": rows}, indent=1))
        print(f"policy transfer, {label}:")
        print(transfer.table(rows))
    if args.transfer_imitation:
        summ = transfer.imitation_transfer(transfer.env_for(pol), policy)
        (out / "transfer_imitation.json").write_text(json.dumps(
            {"policy": pol.label, **{sim: x["scalars"] for sim, x in summ.items()}}, indent=1, default=float))
        print(f"imitation in both simulators, {pol.label} (RMSE against the reference, deg):")
        print(transfer.imitation_table(summ))
    if args.transfer_noisy:
        from mjx_biped.parity.plots import plot_noisy_transfer
        rows = transfer.noisy_transfer_grid(transfer.noisy_env_for(pol), policy, args.noisy_planes,
                                            args.noisy_resolutions, args.noisy_amplitudes, args.noisy_speeds,
                                            trials=args.transfer_trials,
                                            hfield_internal_edge=not args.raw_height_field)
        (out / "transfer_noisy.json").write_text(json.dumps(
            {"policy": pol.label, "hfield_internal_edge": not args.raw_height_field, "rows": rows}, indent=1))
        plot_noisy_transfer({pol.label: rows}, out / "transfer_noisy.png")
        print(f"noisy-plane transfer, {pol.label}:")
        print(transfer.noisy_table(rows))
    print(f"wrote {args.out}/summary.json and plots in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
