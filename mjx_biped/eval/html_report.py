"""``report.html``: one self-contained page of an evaluation's results (opens offline, no file beside it needed).

Built from what ``eval.py`` writes under its ``--out`` directory: the tables and notes of ``table1.md`` (Table 1
with the paper's rows and the imitation columns, the imitation and walk-test tables), every ``*.png`` figure
and every ``*.mp4`` video below the directory, and ``run_info.json`` (commit, versions, command). Figures and
videos are embedded as base64 data URIs. A small script on the page marks each video ``data-ready="1"`` once
the browser has decoded its first frame (``"error"`` if it cannot play it) and each figure once it is drawn,
so a headless browser can check the page (``tests/test_html_report.py``).

    python -m mjx_biped.eval.html_report OUT_DIR      # (re)build OUT_DIR/report.html from an earlier run
"""

from __future__ import annotations

import argparse
import base64
import html
import json
import re
import sys
from pathlib import Path

# What a figure shows, by file name (``report.write_figures`` writes these); other PNGs get their file name.
FIGURE_CAPTIONS = {
    "velocity.png": "Velocity demo: realised against commanded speed (y = x and the +-10 % band).",
    "rotation.png": "Rotation demo: success against ramp angle.",
    "tracking.png": "Tracking demo: desired and actual speed over time.",
    "joints.png": "Joint angles against gait phase at 1.2 m/s, beside the gait data and the generator's reference.",
    "walk.png": "Walk test: distance and speed error per commanded speed.",
    "noisy_range_NP0.png": "Noisy plane NP0: average maximum range against amplitude.",
    "noisy_range_NP1.png": "Noisy plane NP1: average maximum range against amplitude.",
    "noisy_speed.png": "Noisy planes: success against commanded speed (shaded: too slow to reach 10 m in 20 s).",
    "noisy_planes.png": "The noisy-plane terrain profiles.",
}

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1400px; padding: 0 1em; color: #222; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.85em; }
th, td { border: 1px solid #bbb; padding: 0.25em 0.5em; }
th { background: #eee; } td.num { text-align: right; } tr.paper td { color: #555; font-style: italic; }
figure { display: inline-block; margin: 0.5em; vertical-align: top; max-width: 680px; }
figure img, figure video { max-width: 100%; border: 1px solid #ccc; }
figcaption { font-size: 0.85em; } code { background: #f4f4f4; padding: 0 0.2em; }
"""

_SCRIPT = """
for (const v of document.querySelectorAll('video')) {
  const cap = v.parentElement.querySelector('.media-state');
  v.addEventListener('loadeddata', () => { v.dataset.ready = '1';
    cap.textContent = v.duration.toFixed(1) + ' s, ' + v.videoWidth + 'x' + v.videoHeight; });
  v.addEventListener('error', () => { v.dataset.ready = 'error'; cap.textContent = 'this browser cannot play it'; });
}
for (const im of document.querySelectorAll('img')) {
  const mark = () => { im.dataset.ready = im.naturalWidth > 0 ? '1' : 'error'; };
  if (im.complete) mark(); else { im.addEventListener('load', mark); im.addEventListener('error', mark); }
}
"""


def _inline(text: str) -> str:
    """Markdown inline markup of table1.md (``code``, *emphasis*) as HTML, everything else escaped."""
    out = html.escape(text, quote=False)
    out = re.sub(r"`([^`]+)`", r"<code>\1</code>", out)
    return re.sub(r"(?<![\w*])\*([^*]+)\*(?![\w*])", r"<em>\1</em>", out)


def _table(lines: list[str]) -> str:
    cells = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in lines]
    head, rule, body = cells[0], cells[1], cells[2:]
    numeric = [c.endswith(":") for c in rule]
    rows = ["<tr>" + "".join(f"<th>{_inline(c)}</th>" for c in head) + "</tr>"]
    for r in body:
        paper = r and r[0].startswith("*") and r[0].endswith("*")
        tds = "".join(f'<td class="num">{_inline(c)}</td>' if i < len(numeric) and numeric[i] else
                      f"<td>{_inline(c)}</td>" for i, c in enumerate(r))
        rows.append(f'<tr class="paper">{tds}</tr>' if paper else f"<tr>{tds}</tr>")
    return "<table>\n" + "\n".join(rows) + "\n</table>"


def markdown_blocks(md: str) -> str:
    """The pipe tables and paragraphs of a markdown text (what ``report.write_table1`` writes) as HTML."""
    parts, block = [], []
    for line in md.splitlines() + [""]:
        if line.strip():
            block.append(line)
            continue
        if block:
            is_table = len(block) >= 2 and all(ln.lstrip().startswith("|") for ln in block) \
                and set(block[1].replace("|", "").strip()) <= set("-: ")
            parts.append(_table(block) if is_table else "<p>" + _inline(" ".join(block)) + "</p>")
            block = []
    return "\n".join(parts)


def _data_uri(path: Path, mime: str) -> str:
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _figures(out_dir: Path) -> str:
    items = []
    order = list(FIGURE_CAPTIONS)
    for p in sorted(out_dir.rglob("*.png"), key=lambda p: (len(p.relative_to(out_dir).parts),
                                                          order.index(p.name) if p.name in order else len(order),
                                                          p.as_posix())):
        rel = p.relative_to(out_dir).as_posix()
        caption = FIGURE_CAPTIONS.get(p.name, p.name)
        items.append(f'<figure><img alt="{html.escape(rel)}" src="{_data_uri(p, "image/png")}">'
                     f"<figcaption><code>{html.escape(rel)}</code>: {html.escape(caption)}</figcaption></figure>")
    return "\n".join(items) if items else "<p>No figures were written.</p>"


def _videos(out_dir: Path) -> str:
    items = []
    for p in sorted(out_dir.rglob("*.mp4")):
        rel = p.relative_to(out_dir).as_posix()
        items.append(f'<figure><video controls muted loop preload="auto" src="{_data_uri(p, "video/mp4")}">'
                     f"</video><figcaption><code>{html.escape(rel)}</code> "
                     f'(<span class="media-state">loading</span>)</figcaption></figure>')
    return "\n".join(items) if items else "<p>No videos were written (demo <code>videos</code> not run).</p>"


def _run_info(out_dir: Path) -> str:
    path = out_dir / "run_info.json"
    if not path.is_file():
        return "<p>No run_info.json.</p>"
    info = json.loads(path.read_text())
    rows = [("command", " ".join(info.get("argv", []))), ("time (UTC)", info.get("time_utc", "")),
            ("git commit", info.get("git_commit", "")), ("devices", ", ".join(info.get("devices", []))),
            ("seed", str(info.get("seed", ""))),
            ("versions", ", ".join(f"{k} {v}" for k, v in info.get("versions", {}).items()))]
    cfg = info.get("config", {})
    for p in cfg.get("policies", []):
        rows.append(("policy " + p.get("label", ""), p.get("source", "")))
    return "<table>\n" + "\n".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(v))}</td></tr>"
                                   for k, v in rows) + "\n</table>"


def write(out_dir, title: str = "mjx_biped evaluation") -> Path:
    """Write ``out_dir/report.html`` from the evaluation outputs in ``out_dir``; return its path."""
    out_dir = Path(out_dir)
    table = out_dir / "table1.md"
    if not table.is_file():
        raise FileNotFoundError(f"{table} not found: report.html is built from an eval.py output directory "
                                f"(table1.md, figures/, videos/, run_info.json)")
    body = [f"<h1>{html.escape(title)}</h1>",
            f"<p>Results in <code>{html.escape(out_dir.name)}</code>, written by <code>eval.py</code>.</p>",
            "<h2>Table 1, imitation and walk test</h2>", markdown_blocks(table.read_text()),
            "<h2>Figures</h2>", _figures(out_dir), "<h2>Videos</h2>", _videos(out_dir),
            "<h2>Run</h2>", _run_info(out_dir)]
    page = ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{html.escape(title)}</title><style>{_STYLE}</style></head>\n<body>\n"
            + "\n".join(body) + f"\n<script>{_SCRIPT}</script>\n</body></html>\n")
    path = out_dir / "report.html"
    tmp = path.with_suffix(".html.tmp")
    tmp.write_text(page, encoding="utf-8")
    tmp.replace(path)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Build report.html (one self-contained page) from an eval.py "
                                             "output directory.")
    ap.add_argument("out_dir", help="an eval.py --out directory (with table1.md)")
    ap.add_argument("--title", default="mjx_biped evaluation")
    args = ap.parse_args(argv)
    try:
        path = write(args.out_dir, args.title)
    except FileNotFoundError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
