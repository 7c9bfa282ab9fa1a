"""The run directory's logs: metrics.csv rows and the TensorBoard events read back independently of the writer
(the TFRecord framing parsed here, the events with tensorboardX's protobuf classes)."""

from __future__ import annotations

import csv
import math
import struct

from tensorboardX.proto.event_pb2 import Event

from mjx_biped.ppo import runlog
from mjx_biped.ppo.configs import TrainConfig


def read_events(directory) -> list[Event]:
    """Every event of every event file in ``directory`` (TFRecord: u64 length, u32 crc, data, u32 crc)."""
    events = []
    for path in sorted(directory.glob("events.out.tfevents.*")):
        raw = path.read_bytes()
        i = 0
        while i < len(raw):
            (n,) = struct.unpack("<Q", raw[i:i + 8])
            events.append(Event.FromString(raw[i + 12:i + 12 + n]))
            i += 12 + n + 4
    return events


def test_rows_reach_the_csv_and_every_finite_scalar_reaches_tensorboard(tmp_path):
    rows = [{"update": u, "env_steps": 5120 * u, "wall_s": 1.5 * u, "total_loss": 0.25 / u,
             "episode_reward": -3.0 + u, "approx_kl": float("nan") if u == 2 else 0.01 * u} for u in (1, 2, 3)]
    lg = runlog.RunLogger(tmp_path / "run", TrainConfig())
    for r in rows:
        lg.write(r)
    lg.close(total_wall_s=4.5)

    with (tmp_path / "run" / "metrics.csv").open() as fh:
        got = list(csv.DictReader(fh))
    assert [int(r["update"]) for r in got] == [1, 2, 3]
    assert float(got[2]["total_loss"]) == 0.25 / 3 and got[1]["approx_kl"] == "nan"

    scalars = {}   # (tag, step) -> value
    for ev in read_events(tmp_path / "run" / "tb"):
        for v in ev.summary.value:
            assert (v.tag, ev.step) not in scalars, f"{v.tag} written twice at step {ev.step}"
            scalars[(v.tag, ev.step)] = v.simple_value
    expected = {(k, r["env_steps"]): v for r in rows for k, v in r.items()
                if k not in ("update", "env_steps") and math.isfinite(v)}
    assert scalars.keys() == expected.keys()          # the NaN KL of update 2 is left out, nothing else
    for key, v in expected.items():
        assert math.isclose(scalars[key], v, rel_tol=1e-6), key
