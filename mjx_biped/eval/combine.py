"""Table 1 and the figures of policies evaluated before, from their stored results.

``python -m mjx_biped.eval.combine OUT DIR [DIR ...]``: each DIR is an ``eval.py --out`` folder (every policy in
it) or one policy's folder (its ``results.json`` and ``<demo>.npz``). The policies of all of them - from several
``eval.py`` runs, on different machines - go into one Table 1 (mean +- SD over the seeds of each recipe, as
``eval.py`` does), one set of figures and one HTML page in OUT. Nothing is re-run: the values are the stored ones.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mjx_biped import provenance
from mjx_biped.eval import html_report, report, suite


def policy_dirs(path: Path) -> list[Path]:
    """The policy folders under ``path``: itself if it holds ``results.json``, else its subfolders that do."""
    path = Path(path)
    if (path / "results.json").is_file():
        return [path]
    if not path.is_dir():
        raise FileNotFoundError(f"{path}: no such folder (expected an eval.py --out folder or a policy's folder "
                                f"with results.json)")
    found = sorted(p.parent for p in path.glob("*/results.json"))
    if not found:
        raise FileNotFoundError(f"{path}: neither results.json nor */results.json (expected an eval.py --out "
                                f"folder or a policy's folder)")
    return found


def load_all(paths) -> dict:
    """{label: results} of every policy under ``paths``, labels as stored, made unique with ``#2``, ``#3``."""
    dirs = [d for path in paths for d in policy_dirs(path)]
    found = [suite.load_results(d) for d in dirs]
    labels = suite.unique_labels([res["_meta"].get("policy", d.name) for d, res in zip(dirs, found)])
    return dict(zip(labels, found))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m mjx_biped.eval.combine", description=__doc__.split("\n\n")[0])
    ap.add_argument("out", help="folder for table1.md, table1.csv, figures/ and report.html")
    ap.add_argument("dirs", nargs="+", help="eval.py --out folders or single policies' result folders")
    args = ap.parse_args(argv)
    try:
        all_results = load_all(args.dirs)
    except (FileNotFoundError, KeyError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    out = Path(args.out)
    md, csv_path = report.write_table1(all_results, out)
    figs = report.write_figures(all_results, out / "figures")
    provenance.write_run_info(out / "run_info.json", {
        "combined_from": [str(p) for p in args.dirs],
        "policies": [{"label": l, "source": r["_meta"].get("source"), "group": r["_meta"].get("group")}
                     for l, r in all_results.items()]})
    print(md.read_text())
    print(f"wrote {md}, {csv_path}, {len(figs)} figures in {out / 'figures'}, {html_report.write(out)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
