"""Where the time of a profiled rollout goes: a table per thread of a ``jax.profiler.trace`` recording.

    python bench/trace_summary.py TRACE_DIR [--steps N] [--top K]

TRACE_DIR is what ``bench/env_throughput.py --trace`` (or any ``jax.profiler.trace``) wrote; the newest
``*.trace.json.gz`` under it is read. For every thread of every process (on a GPU: the host threads, and one
"thread" per device stream whose events are kernels and copies) it prints the number of events, the busy time
(the union of the events' intervals, so nested events count once), the span from first start to last end and
busy / span, then the ``--top`` event names by summed duration of the busiest device thread, with how often
each ran. With ``--steps``
(the control steps the traced rollout ran) counts and times are also given per control step.
"""

from __future__ import annotations

import argparse
import collections
import gzip
import json
import pathlib


def _union_us(intervals: list[tuple[float, float]]) -> float:
    total, end = 0.0, float("-inf")
    for start, stop in sorted(intervals):
        if stop > end:
            total += stop - max(start, end)
            end = stop
    return total


def summarise(trace_dir: str, steps: int = 0, top: int = 12) -> str:
    files = sorted(pathlib.Path(trace_dir).rglob("*.trace.json.gz"), key=lambda f: f.stat().st_mtime)
    if not files:
        raise FileNotFoundError(f"no *.trace.json.gz under {trace_dir!r}: expected a jax.profiler.trace folder")
    events = json.load(gzip.open(files[-1]))["traceEvents"]
    procs = {e["pid"]: e["args"]["name"] for e in events if e.get("ph") == "M" and e.get("name") == "process_name"}
    threads = {(e["pid"], e["tid"]): e["args"]["name"] for e in events
               if e.get("ph") == "M" and e.get("name") == "thread_name"}
    spans = collections.defaultdict(list)
    names = collections.defaultdict(collections.Counter)
    counts = collections.defaultdict(collections.Counter)
    for e in events:
        if e.get("ph") == "X" and "dur" in e:
            key = (e["pid"], e.get("tid"))
            spans[key].append((e["ts"], e["ts"] + e["dur"]))
            names[key][e["name"]] += e["dur"]
            counts[key][e["name"]] += 1
    per = f"{'events/step':>12} {'busy ms/step':>13}" if steps else ""
    lines = [f"trace {files[-1]}", f"{'process / thread':<58} {'events':>8} {'busy ms':>9} {'span ms':>9} "
                                   f"{'busy/span':>9} {per}"]
    for key in sorted(spans, key=lambda k: (procs.get(k[0], ""), threads.get(k, ""))):
        iv = spans[key]
        busy, span = _union_us(iv) / 1e3, (max(b for _, b in iv) - min(a for a, _ in iv)) / 1e3
        label = f"{procs.get(key[0], key[0])} / {threads.get(key, key[1])}"[:58]
        extra = f"{len(iv) / steps:>12.1f} {busy / steps:>13.3f}" if steps else ""
        lines.append(f"{label:<58} {len(iv):>8d} {busy:>9.1f} {span:>9.1f} {busy / max(span, 1e-9):>9.2f} {extra}")
    device = [k for k in spans if "device" in str(procs.get(k[0], "")).lower()]
    if device:
        busiest = max(device, key=lambda k: len(spans[k]))
        lines.append(f"top {top} event names of {procs[busiest[0]]} / {threads.get(busiest, busiest[1])}, "
                     f"summed ms{' (and per control step)' if steps else ''}, launches{' per step' if steps else ''}:")
        for name, dur_us in names[busiest].most_common(top):
            k = counts[busiest][name]
            lines.append(f"  {dur_us / 1e3:>9.2f}{f' {dur_us / 1e3 / steps:>8.3f}' if steps else ''} "
                         f"{k / (steps or 1):>7.1f}  {name[:90]}")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("trace_dir")
    p.add_argument("--steps", type=int, default=0, help="control steps in the traced rollout (per-step columns)")
    p.add_argument("--top", type=int, default=12)
    a = p.parse_args()
    print(summarise(a.trace_dir, a.steps, a.top))


if __name__ == "__main__":
    main()
