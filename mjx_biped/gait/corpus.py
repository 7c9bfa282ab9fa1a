"""Build a gait corpus file from a local copy of the Schreiber & Moissenet (2019) dataset.

    python -m mjx_biped.gait.corpus --schreiber DIR --out FILE.npz [--cutoff-hz 5] [--rate-hz 10]

Reads the dataset's layout only: walking trials ``DIR/<subject>/<subject>_C<k>_<nn>.c3d`` (the file's subject
prefix equal to its folder's name, the folder directly in ``DIR``); the subject id is the folder's name, the
trial id the file stem. Any other ``.c3d`` file under ``DIR`` is listed with the reason it was left out, and a
directory holding no trial in that layout is refused (exit status 2). Static trials (``*_ST.c3d``) are not
walking trials and are ignored (``--static-ankle-offset`` uses them for the ankle zero). Every trial goes through
:func:`mjx_biped.gait.segmentation.read_gait_trial`; a trial that fails is reported with its reason and skipped,
never aborting the build. Prints per-subject progress and a count summary, writes a
:class:`~mjx_biped.gait.cycles.GaitCorpus` with its metadata (source, ``synthetic=False``, filter settings,
per-trial errors, the dataset's citation and CC BY 4.0 licence). Exit status 1 when no cycle could be read.

The dataset itself is not shipped (CC BY 4.0, figshare doi:10.6084/m9.figshare.7734767): point ``DIR`` at a
local copy.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
import time
from collections import defaultdict
from pathlib import Path

from mjx_biped.gait.c3d import DATASET_CITATION, DATASET_LICENCE, C3DGaitError
from mjx_biped.gait.segmentation import GaitConfig, corpus_from_trials, read_gait_trial, static_ankle_offset

TRIAL_RE = re.compile(r"^(?P<subject>.+)_C(?P<condition>\d+)_(?P<number>\d+)\.c3d$", re.IGNORECASE)
STATIC_RE = re.compile(r"_ST\.c3d$", re.IGNORECASE)


def _natural(s: str):
    return [int(x) if x.isdigit() else x.lower() for x in re.split(r"(\d+)", s)]


LAYOUT = "<subject>/<subject>_C<k>_<nn>.c3d"


def find_trials(root: Path) -> tuple[dict[str, list[Path]], list[Path], list[tuple[Path, str]], dict[str, Path]]:
    """(trials by subject folder, static trials, [(other .c3d file, why it was left out)], static trial by
    subject), in the dataset's layout ``LAYOUT`` directly under ``root``."""
    trials: dict[str, list[Path]] = defaultdict(list)
    statics, others, static_by_subject = [], [], {}
    root = Path(root)
    for f in sorted(root.rglob("*"), key=lambda x: _natural(str(x))):
        if not f.is_file() or f.suffix.lower() != ".c3d":
            continue
        if f.parent.parent != root:
            others.append((f, f"not in a subject folder directly under {root} (expected {LAYOUT})"))
            continue
        if STATIC_RE.search(f.name):
            statics.append(f)
            static_by_subject.setdefault(f.parent.name, f)
            continue
        m = TRIAL_RE.match(f.name)
        if m is None:
            others.append((f, "name is not <subject>_C<k>_<nn>.c3d"))
        elif m["subject"].lower() != f.parent.name.lower():
            others.append((f, f"subject prefix {m['subject']!r} differs from its folder {f.parent.name!r}"))
        else:
            trials[f.parent.name].append(f)
    return dict(sorted(trials.items(), key=lambda kv: _natural(kv[0]))), statics, others, static_by_subject


def build(root: Path, config: GaitConfig, *, static_offset: bool = False, out=sys.stdout):
    """Read every trial under ``root``; return (trials that gave cycles, skipped [(file, reason)], counts)."""
    def say(msg):
        print(msg, file=out, flush=True)

    by_subject, statics, others, static_by_subject = find_trials(root)
    n_found = sum(len(v) for v in by_subject.values())
    say(f"{root}: {n_found} walking trials of {len(by_subject)} subjects, "
        f"static trials ignored: {len(statics)}" + (f", other .c3d files ignored: {len(others)}" if others else ""))
    for f, why in others:
        say(f"  ignored ({why}): {f}")
    good, skipped, offsets = [], [], {}
    n_rejected = 0
    for subject, files in by_subject.items():
        t0 = time.perf_counter()
        offset = (0.0, 0.0)
        if static_offset:
            st = static_by_subject.get(subject)
            try:
                if st is None:
                    raise C3DGaitError(root / subject, "no static trial *_ST.c3d for the ankle offset")
                offset = tuple(float(x) for x in static_ankle_offset(st, config.max_gap_s))
            except C3DGaitError as e:
                say(f"  [{subject}] ankle offset 0 (static trial unusable: {e})")
            offsets[subject] = list(offset)
        n_ok, n_cyc, n_rej = 0, 0, 0
        for f in files:
            try:
                tc = read_gait_trial(f, config, subject=subject, trial_name=f.stem, ankle_offset_rad=offset)
            except C3DGaitError as e:
                skipped.append((str(f), e.problem))
                say(f"  SKIP {f.name}: {e.problem}")
                continue
            except Exception as e:  # an unforeseen failure in one trial must not abort the build
                reason = f"unexpected {type(e).__name__}: {e}"
                skipped.append((str(f), reason))
                say(f"  SKIP {f.name}: {reason}")
                continue
            good.append(tc)
            if tc.rejected:
                say(f"  {f.name}: {len(tc)} cycles kept, {len(tc.rejected)} rejected: " + "; ".join(tc.rejected))
            n_ok += 1
            n_cyc += len(tc)
            n_rej += len(tc.rejected)
        n_rejected += n_rej
        say(f"[{subject}] {len(files)} trials: {n_ok} read, {len(files) - n_ok} skipped; {n_cyc} cycles"
            + (f" ({n_rej} rejected)" if n_rej else "") + f"  [{time.perf_counter() - t0:.1f} s]")
    counts = dict(n_trials_found=n_found, n_trials_read=len(good), n_trials_skipped=len(skipped),
                  n_cycles=sum(len(t) for t in good), n_cycles_rejected=n_rejected, n_static_ignored=len(statics),
                  ankle_offsets_rad=offsets)
    return good, skipped, counts


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mjx_biped.gait.corpus", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--schreiber", required=True, type=Path, metavar="DIR",
                    help="local copy of the Schreiber & Moissenet 2019 dataset (<subject>/<subject>_C<k>_<nn>.c3d)")
    ap.add_argument("--out", required=True, type=Path, metavar="FILE.npz", help="corpus file to write")
    ap.add_argument("--cutoff-hz", type=float, default=5.0,
                    help="Butterworth low-pass cut-off (default 5 Hz as the paper; the authors' code uses 4)")
    ap.add_argument("--rate-hz", type=float, default=10.0, help="down-sampled rate (default 10 Hz; 0 = keep)")
    ap.add_argument("--filter-order", type=int, default=4)
    ap.add_argument("--max-gap-s", type=float, default=0.1, help="longest marker gap filled (s)")
    ap.add_argument("--static-ankle-offset", action="store_true",
                    help="zero each subject's ankles at their static trial (*_ST.c3d) instead of the geometric "
                         "zero (foot vector at right angles to the shank)")
    args = ap.parse_args(argv)
    if not args.schreiber.is_dir():
        print(f"error: --schreiber {args.schreiber} is not a directory", file=sys.stderr)
        return 2
    try:
        config = GaitConfig(cutoff_hz=args.cutoff_hz, rate_hz=args.rate_hz or None, filter_order=args.filter_order,
                            max_gap_s=args.max_gap_s)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    by_subject, _, others, _ = find_trials(args.schreiber)
    if not by_subject:
        print(f"error: {args.schreiber} holds no walking trial in the dataset's layout {LAYOUT} (a local copy of "
              f"the Schreiber & Moissenet 2019 dataset is expected); {len(others)} other .c3d file(s)"
              + "".join(f"\n  {f}: {why}" for f, why in others[:10]), file=sys.stderr)
        return 2
    good, skipped, counts = build(args.schreiber, config, static_offset=args.static_ankle_offset)
    print(f"summary: trials found: {counts['n_trials_found']}, trials read: {counts['n_trials_read']}, "
          f"skipped: {counts['n_trials_skipped']}, cycles: {counts['n_cycles']} "
          f"(rejected cycles: {counts['n_cycles_rejected']}), static trials ignored: {counts['n_static_ignored']}")
    if not counts["n_cycles"]:
        print(f"error: no gait cycle could be read from {args.schreiber}; nothing written", file=sys.stderr)
        return 1
    metadata = dict(
        source=f"Schreiber & Moissenet 2019 gait dataset, C3D files read from a local copy ({args.schreiber})",
        synthetic=False,
        citation=DATASET_CITATION,
        licence=DATASET_LICENCE,
        attribution="Derived from the Schreiber & Moissenet (2019) dataset, CC BY 4.0; sagittal angles, cycles "
                    "and speeds computed by mjx_biped.gait.segmentation",
        reader="mjx_biped.gait.c3d",
        cutoff_hz=config.cutoff_hz,
        rate_hz=config.rate_hz,
        filter=f"Butterworth order {config.filter_order}, zero-phase (sosfiltfilt), on marker trajectories",
        config=dataclasses.asdict(config),
        ankle_zero="static trial per subject" if args.static_ankle_offset
        else "geometric: calcaneus->M1 vector at right angles to the shank",
        trial_errors=len(skipped),
        skipped_trials=[dict(file=f, reason=r) for f, r in skipped],
        **{k: v for k, v in counts.items()},
    )
    corpus = corpus_from_trials(good, metadata)
    corpus.save(args.out)
    print(f"wrote {args.out}: {len(corpus)} cycles of {len(corpus.subjects)} subjects")
    return 0


if __name__ == "__main__":
    sys.exit(main())
