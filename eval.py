#!/usr/bin/env python
"""Evaluate trained policies on the paper's demos: Table 1, figures and videos.

    python eval.py                                  # every checkpoint shipped in assets/checkpoints/
    python eval.py --checkpoint runs/c1_s0 runs/c1_s1 --out results/eval
    python eval.py --demos velocity,tracking --trials 2
    python eval.py --quick --untrained config1      # CPU smoke run of the pipeline, untrained policy
    python eval.py --simbicon                       # the CMA-ES SIMBICON baseline (assets/baselines/simbicon.json)

Writes under --out: report.html (everything below on one self-contained page), table1.md, table1.csv,
figures/*.png, videos/<policy>/*.mp4, <policy>/results.json and <demo>.npz (per-cell results), run_info.json
(this command's exact config, package versions, device, commit). The per-policy files are written after every
pool (``"partial": true`` in results.json until the end), so a run stopped part-way keeps the pools it finished:
``python -m mjx_biped.eval.combine OUT DIR`` builds Table 1 from them.
Demos: velocity, rotation, noisy, tracking, joints, videos, walk (mjx_biped/eval/demos.py defines the grids;
mjx_biped/eval/metrics.py the metrics). Rendering: MUJOCO_GL=egl on a GPU machine, osmesa on CPU (package
libosmesa6); chosen automatically when MUJOCO_GL is unset and the videos demo runs (egl only where libEGL is found).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from mjx_biped.eval import cli          # flag definitions only: MuJoCo is imported later, after MUJOCO_GL


def parse_args(argv=None):
    summary, _, details = __doc__.partition("\n\n")
    p = argparse.ArgumentParser(description=summary, formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog=details)
    p.add_argument("--checkpoint", nargs="+", metavar="PATH",
                   help="checkpoint(s): a train.py run directory, its checkpoints/ directory or one numbered step "
                        "(default: every checkpoint under assets/checkpoints/)")
    p.add_argument("--untrained", nargs="+", metavar="CONFIG",
                   help="evaluate freshly initialised (untrained) policies of these configurations instead "
                        "(a smoke test of the pipeline; labelled 'untrained' everywhere)")
    p.add_argument("--simbicon", nargs="?", const="", metavar="JSON",
                   help="also evaluate the CMA-ES SIMBICON baseline (parameter file; default the shipped "
                        "assets/baselines/simbicon.json); alone, only the baseline. Without --checkpoint, "
                        "--untrained and --simbicon the shipped baseline is evaluated beside the shipped checkpoints")
    p.add_argument("--demos", default=",".join(("velocity", "rotation", "noisy", "tracking", "joints", "videos", "walk")),
                   help="comma-separated demos (default: all): velocity, rotation, noisy, tracking, joints, videos, walk")
    p.add_argument("--out", default="results/eval", help="output directory (default: results/eval)")
    p.add_argument("--trials", type=int, default=None, help="trials per grid cell (default: each demo's own)")
    p.add_argument("--quick", action="store_true", help="small grids and short episodes (minutes on a CPU)")
    p.add_argument("--seed", type=int, default=0, help="seed of the trials' reset draws (default 0)")
    p.add_argument("--max-batch", type=int, default=None,
                   help="split demos into chunks of at most this many trials (default: no split on a GPU, 310 on a "
                        "CPU, where bigger pools have hung)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--batch-policies", action="store_true",
                   help="evaluate the checkpoints that share a network architecture (and whose environments differ "
                        "only in numbers such as the reference switch) as ONE batch per pool: much less time for "
                        "many checkpoints; each one's results equal its own evaluation up to float round-off")
    p.add_argument("--video-size", default="640x480", help="video WIDTHxHEIGHT (even, <= 640x480)")
    p.add_argument("--env-override", action="append", default=[], metavar="PATH=VALUE",
                   help="evaluate under a changed environment rule, over each policy's training environment "
                        "(repeatable; JSON values), e.g. reward.terminate_height_range_m=[0.8,1.45], the authors' "
                        "code's termination band; labels and groups gain '[eval PATH=VALUE]', so these results "
                        "never stand in for the default evaluation's. The ground, durations and solver are the "
                        "evaluation's own and cannot be overridden")
    advanced = cli.add_pool_arguments(p)
    advanced.add_argument("--compile-cache", metavar="DIR",
                   help="persistent XLA compilation cache: a second evaluation of the same setup skips compiling")
    return p.parse_args(argv)


def gl_backend(demos, gpu: bool, egl_found: bool) -> str | None:
    """The ``MUJOCO_GL`` to set when it is unset: only when a demo renders (``videos``), ``egl`` on a GPU
    machine whose libEGL is found, else ``osmesa``; None (leave mujoco's default, which imports on a machine
    without any GL library) when nothing renders."""
    if "videos" not in demos:
        return None
    return "egl" if gpu and egl_found else "osmesa"


def _set_gl(demos):
    """Before anything imports mujoco (it reads MUJOCO_GL on import). MUJOCO_GL=egl without a usable libEGL
    fails at ``import mujoco``, so it is only chosen where libEGL is found."""
    if "MUJOCO_GL" in os.environ:
        return
    import ctypes.util
    import jax
    gl = gl_backend(demos, jax.default_backend() == "gpu", ctypes.util.find_library("EGL") is not None)
    if gl is not None:
        os.environ["MUJOCO_GL"] = gl
        os.environ.setdefault("PYOPENGL_PLATFORM", gl)


def main(argv=None) -> int:
    args = parse_args(argv)
    demos = tuple(d.strip() for d in args.demos.split(",") if d.strip())
    _set_gl(demos)
    from mjx_biped.eval import demos as demos_lib
    bad = sorted(set(demos) - set(demos_lib.DEMOS))
    if bad or not demos:
        print(f"error: unknown or empty --demos {bad or args.demos!r}; known: {', '.join(demos_lib.DEMOS)}",
              file=sys.stderr)
        return 2
    if args.trials is not None and args.trials < 1:
        print("error: --trials must be >= 1", file=sys.stderr)
        return 2
    if args.max_batch is not None and args.max_batch < 1:
        print("error: --max-batch must be >= 1", file=sys.stderr)
        return 2
    try:
        vw, vh = (int(v) for v in args.video_size.lower().split("x"))
    except ValueError:
        print(f"error: --video-size {args.video_size!r} is not WIDTHxHEIGHT", file=sys.stderr)
        return 2
    if args.checkpoint and args.untrained:
        print("error: give --checkpoint or --untrained, not both", file=sys.stderr)
        return 2

    if args.compile_cache:
        from mjx_biped import compile_cache
        try:
            compile_cache.enable(args.compile_cache)
        except ValueError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
    from mjx_biped.eval import policy as policy_lib
    from mjx_biped.baselines import simbicon
    if args.simbicon is not None:
        baseline = Path(args.simbicon or simbicon.DEFAULT_PATH)
    elif not (args.checkpoint or args.untrained) and simbicon.DEFAULT_PATH.is_file():
        baseline = simbicon.DEFAULT_PATH
    else:
        baseline = None
    if args.untrained:
        sources = [("untrained", name) for name in args.untrained]
    elif args.simbicon is not None and not args.checkpoint:
        sources = []
    else:
        paths = [Path(p) for p in args.checkpoint] if args.checkpoint else \
            policy_lib.find_checkpoints(policy_lib.CHECKPOINTS_DIR)
        if not paths:
            print(f"error: no shipped checkpoint in {policy_lib.CHECKPOINTS_DIR}/ (no trained policy has been "
                  f"shipped yet). Train one with train.py and pass its run directory with --checkpoint PATH (or "
                  f"ship it: `python -m mjx_biped.ppo.policy export RUN_DIR assets/checkpoints/NAME`), or run "
                  f"`python eval.py --quick --untrained config1` for a smoke test of the pipeline.",
                  file=sys.stderr)
            return 1
        sources = [("checkpoint", p) for p in paths]

    from mjx_biped import provenance
    from mjx_biped.eval import html_report, report, suite, video
    from mjx_biped.ppo.configs import parse_env_override
    try:
        env_overrides = suite.eval_overrides([parse_env_override(item) for item in args.env_override])
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    tag = suite.override_tag(env_overrides)

    policies = []
    for kind, src in sources:
        try:
            pol = policy_lib.untrained(src) if kind == "untrained" else policy_lib.load(src)
        except (FileNotFoundError, ValueError, KeyError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
        policies.append(pol)
    if baseline is not None:
        try:
            policies.append(simbicon.as_policy(baseline))
        except (FileNotFoundError, ValueError) as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
    labels = suite.unique_labels([p.label + tag for p in policies])

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = suite.EvalConfig(demos=demos, quick=args.quick, trials=args.trials, seed=args.seed,
                           max_batch=args.max_batch, progress=not args.no_progress, env_overrides=env_overrides,
                           **cli.pool_options(args))
    try:
        cfg = cfg.resolved()
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    relabelled = [_relabel(pol, label, pol.group + tag) for label, pol in zip(labels, policies)]
    run_info = {"eval": cfg.to_dict(), "policies": [{"label": p.label, "source": p.source, "group": p.group}
                                                    for p in relabelled],
                "out": str(out), "mujoco_gl": os.environ.get("MUJOCO_GL")}
    provenance.write_run_info(out / "run_info.json", run_info, seed=args.seed)
    t0 = time.perf_counter()
    ev = suite.Evaluator(cfg)
    all_results = {}
    try:
        if args.batch_policies:
            groups = suite.batch_groups(relabelled)
            print(f"== {len(relabelled)} policies in {len(groups)} batch(es): "
                  + "; ".join(", ".join(labels[i] for i in g) for g in groups))
            res = ev.evaluate_many(relabelled, [out / suite.slug(label) for label in labels])
            all_results = dict(zip(labels, res))
        else:
            for label, pol in zip(labels, relabelled):
                print(f"== {label}: {pol.source}")
                all_results[label] = ev.evaluate(pol, out / suite.slug(label))
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    md, csv_path = report.write_table1(all_results, out)
    figs = report.write_figures(all_results, out / "figures")
    print(f"wrote {md}, {csv_path}, {len(figs)} figures in {out / 'figures'}")
    video_notes = _videos(all_results, policies, labels, out / "videos", (vh, vw), video)
    print(md.read_text())
    print(f"total {time.perf_counter() - t0:.1f} s")
    provenance.write_run_info(out / "run_info.json", {
        **run_info, "videos": video_notes,
        "timings_s": {l: r["_meta"]["timings_s"] for l, r in all_results.items()},
        "total_s": time.perf_counter() - t0}, seed=args.seed)
    page = html_report.write(out)
    print(f"wrote {page}: Table 1, figures and videos on one page (open it in a browser)")
    return 0


def _relabel(pol, label, group):
    import dataclasses
    return dataclasses.replace(pol, label=label, group=group)


def _videos(all_results, policies, labels, out_dir, size, video):
    from mjx_biped.eval import demos as demos_lib
    from mjx_biped.eval.suite import slug
    notes = []
    by_name = {d.name: d for d in demos_lib.make_demos(("videos",))}
    for label, pol in zip(labels, policies):
        res = all_results[label]
        for dname in ("videos_plane", "videos_noisy"):
            if dname not in res:
                continue
            a = res[dname]["arrays"]
            for walk in demos_lib.video_walks(by_name[dname]):
                i = walk["index"]
                end = min(int(a["fall_step"][i]) + 50, a["qpos"].shape[1])   # 0.5 s after a fall
                terrain = {k: walk[k] for k in ("ramp_deg", "plane", "resolution_m", "amplitude_m") if k in walk}
                path = out_dir / slug(label) / f"{walk['name']}.mp4"
                try:
                    p, n = video.write_walk(path, a["qpos"][i, :end], torso_actuation=pol.torso_actuation,
                                            height=size[0], width=size[1], **terrain)
                    notes.append(f"{p} ({n} frames)")
                    print(f"  video {p} ({n} frames)")
                except Exception as e:  # rendering needs an OpenGL backend; say which one failed and go on
                    msg = (f"video {path} NOT written: {type(e).__name__}: {e} (MUJOCO_GL="
                           f"{os.environ.get('MUJOCO_GL')}; on CPU install libosmesa6 and use MUJOCO_GL=osmesa)")
                    print("  WARNING: " + msg, file=sys.stderr)
                    notes.append(msg)
    return notes


if __name__ == "__main__":
    sys.exit(main())
