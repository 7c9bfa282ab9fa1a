"""``bench/trace_summary.py`` on a hand-made profiler trace: busy time is the union of intervals, counts and
per-step figures are what the events say."""

import gzip
import importlib.util
import json
from pathlib import Path

import pytest

_spec = importlib.util.spec_from_file_location(
    "trace_summary", Path(__file__).resolve().parent.parent / "bench" / "trace_summary.py")
trace_summary = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(trace_summary)


def test_union_counts_overlaps_once():
    assert trace_summary._union_us([(0, 10), (5, 15), (20, 25)]) == 20
    assert trace_summary._union_us([(0, 10), (2, 3)]) == 10        # nested
    assert trace_summary._union_us([]) == 0


def test_summary_of_a_hand_made_gpu_trace(tmp_path):
    events = [
        {"ph": "M", "name": "process_name", "pid": 1, "args": {"name": "/device:GPU:0"}},
        {"ph": "M", "name": "thread_name", "pid": 1, "tid": 7, "args": {"name": "Stream #14"}},
        {"ph": "X", "pid": 1, "tid": 7, "ts": 0.0, "dur": 2000.0, "name": "potrf"},
        {"ph": "X", "pid": 1, "tid": 7, "ts": 3000.0, "dur": 1000.0, "name": "fusion_a"},
        {"ph": "X", "pid": 1, "tid": 7, "ts": 5000.0, "dur": 1000.0, "name": "fusion_a"},
    ]
    run = tmp_path / "plugins" / "profile" / "run"
    run.mkdir(parents=True)
    with gzip.open(run / "host.trace.json.gz", "wt") as f:
        json.dump({"traceEvents": events}, f)
    text = trace_summary.summarise(str(tmp_path), steps=2, top=5)
    row = next(line for line in text.splitlines() if line.startswith("/device:GPU:0 / Stream #14"))
    # events 3, busy 4.0 ms, span 6.0 ms, busy/span 0.67, 1.5 events and 2.0 busy ms per step
    assert row.split()[-6:] == ["3", "4.0", "6.0", "0.67", "1.5", "2.000"]
    top = {t.split()[-1]: t.split()[:3] for t in text.splitlines()[-2:]}
    assert top == {"potrf": ["2.00", "1.000", "0.5"], "fusion_a": ["2.00", "1.000", "1.0"]}   # ms, ms/step, launches/step


def test_a_folder_without_a_trace_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="no \\*.trace.json.gz under"):
        trace_summary.summarise(str(tmp_path))
