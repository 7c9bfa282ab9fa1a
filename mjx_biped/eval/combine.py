"""Table 1 and the figures of policies evaluated before, from their stored results.

``python -m mjx_biped.eval.combine OUT DIR [DIR ...]``: each DIR is an ``eval.py --out`` folder (every policy in
it) or one policy's folder (its ``results.json`` and ``<demo>.npz``). The policies of all of them - from several
``eval.py`` runs, on different machines - go into one Table 1 (mean +- SD over the seeds of each recipe, as
``eval.py`` does), one set of figures and one HTML page in OUT. Nothing is re-run: the values are the stored ones.

One policy evaluated in parts - Table 1 on a GPU, the walk test and joints on a CPU - is one row: results with the
same ``fingerprint`` (a hash of the weights, ``Policy.fingerprint``), the same evaluation env overrides
(``eval.py --env-override``) and no demo in common are merged, so its
imitation columns stand beside its Table-1 values. Results stored before fingerprints were recorded stay apart.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mjx_biped import provenance
from mjx_biped.eval import demos as demos_lib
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


def _demos(res: dict) -> set:
    return {k for k in res if not k.startswith("_")}


def _parts(res: dict) -> list[dict]:
    """What each evaluation contributed to ``res``: its source, label, demos and settings."""
    meta = res["_meta"]
    return meta.get("merged_from") or [{"policy": meta.get("policy"), "source": meta.get("source"),
                                        "demos": sorted(_demos(res)), "eval_config": meta.get("eval_config")}]


def _merged(a: dict, b: dict) -> dict:
    """``a`` and ``b`` (one policy, no demo in common) as one result. Its metadata is that of the part holding
    Table 1's demos (else ``a``'s), so that seeds group by the Table-1 grid; ``merged_from`` lists the parts."""
    has_table = lambda r: bool(_demos(r) & set(demos_lib.TABLE_DEMOS))
    first, second = (b, a) if has_table(b) and not has_table(a) else (a, b)
    meta = {**first["_meta"], "merged_from": _parts(first) + _parts(second)}
    for key in ("timings_s", "grid_sizes"):
        meta[key] = {**second["_meta"].get(key, {}), **first["_meta"].get(key, {})}
    return {**{k: v for k, v in second.items() if k != "_meta"}, **{k: v for k, v in first.items() if k != "_meta"},
            "_meta": meta}


def _merge_key(res: dict):
    """One policy evaluated under one environment: its fingerprint and the evaluation's env overrides
    (``EvalConfig.env_overrides``; results under another rule are not parts of the default evaluation), or None
    without a fingerprint."""
    fp = res["_meta"].get("fingerprint")
    over = (res["_meta"].get("eval_config") or {}).get("env_overrides") or ()
    return (fp, repr([list(item) for item in over])) if fp else None


def merge_same_policy(found: list[dict]) -> list[dict]:
    """``found`` with the results of one policy (equal fingerprints, evaluated under the same env overrides) and
    disjoint demos merged (``_merged``), in the order each policy first appears; results without a fingerprint,
    or sharing a demo, stay apart."""
    out, index_of = [], {}
    for res in found:
        fp = _merge_key(res)
        j = index_of.get(fp) if fp else None
        if j is not None and not _demos(res) & _demos(out[j]):
            out[j] = _merged(out[j], res)
            continue
        if fp and fp not in index_of:
            index_of[fp] = len(out)
        out.append(res)
    return out


def load_all(paths) -> dict:
    """{label: results} of every policy under ``paths`` (one policy's parts merged: ``merge_same_policy``),
    labels as stored, made unique with ``#2``, ``#3``."""
    found = []
    for d in (d for path in paths for d in policy_dirs(path)):
        res = suite.load_results(d)
        res["_meta"].setdefault("policy", d.name)
        if res["_meta"].get("partial"):
            print(f"note: {d}: a partial result (its evaluation stopped before the end): only "
                  f"{', '.join(sorted(_demos(res)))}", file=sys.stderr)
        found.append(res)
    found = merge_same_policy(found)
    labels = suite.unique_labels([res["_meta"]["policy"] for res in found])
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
