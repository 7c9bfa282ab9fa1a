"""Where in the gait cycle a policy's imitation error lies: one joint's error split by phase window.

    python scripts/imitation_by_phase.py OUT/POLICY/joints.npz [...] [--joint ankle] [--speed-mps 1.2]

Reads the joints demo's ``joints.npz`` (``python eval.py --checkpoint CKPT --demos joints``: mean joint angles of
the policy and the generator's reference per speed, binned by the reference phase: 0 = right foot strike, the
left foot strikes at 0.5) and prints per file: the joint's RMSE against the reference for the right and left leg,
the share of the right leg's squared error in each window of ``WINDOWS`` (terminal swing and heel strike, stance,
push-off, swing; a bin centred on a boundary belongs to the later window), its range,
and the right foot's angle in the lab frame (torso pitch + hip + knee + ankle; 0 = sole level) of the policy and
of the reference (torso upright) at a few phases - whether the stance foot is flat. A diagnostic,
not a test.
"""

from __future__ import annotations

import argparse

import numpy as np

JOINTS = ("hip", "knee", "ankle")
# (label, phase windows [lo, hi)) - heel strike at 0
WINDOWS = (("terminal swing + heel strike 0.85-0.05", ((0.85, 1.0), (0.0, 0.05))),
           ("stance 0.05-0.45", ((0.05, 0.45),)), ("push-off 0.45-0.65", ((0.45, 0.65),)),
           ("swing 0.65-0.85", ((0.65, 0.85),)))
FOOT_PHASES = (0.07, 0.19, 0.31, 0.43, 0.49, 0.55)


def by_phase(path: str, joint: str, speed_mps: float) -> dict:
    d = np.load(path)
    missing = {"speed_mps", "q_mean_rad", "q_ref_rad", "phase"} - set(d.files)
    if missing:
        raise SystemExit(f"{path}: not a joints demo file of this version (lacks {sorted(missing)}; has "
                         f"{sorted(d.files)}): re-run `python eval.py --checkpoint CKPT --demos joints`")
    speeds = np.asarray(d["speed_mps"])
    i = int(np.argmin(np.abs(speeds - speed_mps)))
    if abs(speeds[i] - speed_mps) > 1e-6:
        raise SystemExit(f"{path}: no joints data at {speed_mps} m/s (speeds: {speeds.tolist()})")
    j = JOINTS.index(joint)
    q = np.degrees(d["q_mean_rad"][i])          # [bins, 7]: torso, right hip, knee, ankle, left hip, knee, ankle
    ref = np.degrees(d["q_ref_rad"][i])         # [bins, 6]: gait order
    phase = np.asarray(d["phase"])
    err_r, err_l = q[:, 1 + j] - ref[:, j], q[:, 4 + j] - ref[:, 3 + j]
    shares = {}
    for label, spans in WINDOWS:
        m = np.zeros(phase.shape, bool)
        for lo, hi in spans:
            m |= (phase >= lo - 1e-6) & (phase < hi - 1e-6)
        shares[label] = float(np.sum(err_r[m] ** 2) / np.sum(err_r ** 2))
    foot = lambda k: int(np.argmin(np.abs(phase - k)))
    return dict(rmse_r=float(np.sqrt(np.mean(err_r ** 2))), rmse_l=float(np.sqrt(np.mean(err_l ** 2))),
                shares=shares, err_min=float(err_r.min()), err_max=float(err_r.max()),
                foot_policy=[float(q[foot(k), :4].sum()) for k in FOOT_PHASES],
                foot_reference=[float(ref[foot(k), :3].sum()) for k in FOOT_PHASES])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("joints_npz", nargs="+")
    ap.add_argument("--joint", choices=JOINTS, default="ankle")
    ap.add_argument("--speed-mps", type=float, default=1.2)
    args = ap.parse_args(argv)
    for path in args.joints_npz:
        r = by_phase(path, args.joint, args.speed_mps)
        print(f"{path}: {args.joint} at {args.speed_mps} m/s, RMSE vs reference right / left "
              f"{r['rmse_r']:.1f} / {r['rmse_l']:.1f} deg; right-leg error {r['err_min']:+.0f} to {r['err_max']:+.0f} deg")
        for label, share in r["shares"].items():
            print(f"  {label:40s} {share:6.0%} of the squared error")
        print("  right foot angle (deg) at phase " + " ".join(f"{k:6.2f}" for k in FOOT_PHASES))
        print("    policy                        " + " ".join(f"{x:6.1f}" for x in r["foot_policy"]))
        print("    reference (torso upright)     " + " ".join(f"{x:6.1f}" for x in r["foot_reference"]))


if __name__ == "__main__":
    main()
