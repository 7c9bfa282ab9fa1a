"""The gait corpus: one record per gait cycle, and its file format.

Cycle representation (the project's reading of the paper's "32-point FFT of a cycle")
-------------------------------------------------------------------------------------
A cycle runs from one right foot strike to the next. Its six joint angles are resampled to
``N_SAMPLES = 32`` equally spaced *phase* samples (sample ``j`` at phase ``j / 32``, phase 0 = right foot
strike), so the 32-point FFT holds harmonics 0..16 of the stride frequency. The cycle's duration is kept
as a separate label (``period_s``) and predicted by the generator, so the reference steps at the data's
cadence for the commanded speed. (The paper's "32 frames at 10 Hz = 3.2 s" would put a fraction of a
stride, or several, into the window; the authors tile or crop; both make the period ambiguous.)

File format (``.npz``)
----------------------
``cycles_rad`` float32 [n, 32, 6] robot convention, ``GAIT_JOINTS`` order
``period_s``   float32 [n]      cycle duration (s)
``speed_mps``  float32 [n]      mean forward walking speed over the cycle
``leg_length_m`` float32 [n, 2] (right, left)
``subject``    str [n], ``trial`` str [n]
``metadata``   JSON string: at least ``source`` and ``synthetic`` (bool), plus licence / attribution.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from mjx_biped.gait.conventions import GAIT_JOINTS

N_SAMPLES = 32
N_JOINTS = len(GAIT_JOINTS)


@dataclasses.dataclass(frozen=True)
class GaitCorpus:
    cycles_rad: np.ndarray
    period_s: np.ndarray
    speed_mps: np.ndarray
    leg_length_m: np.ndarray
    subject: np.ndarray
    trial: np.ndarray
    metadata: dict

    def __post_init__(self):
        n = self.cycles_rad.shape[0] if np.ndim(self.cycles_rad) == 3 else -1
        expect = {
            "cycles_rad": (n, N_SAMPLES, N_JOINTS),
            "period_s": (n,),
            "speed_mps": (n,),
            "leg_length_m": (n, 2),
            "subject": (n,),
            "trial": (n,),
        }
        for name, shape in expect.items():
            got = np.shape(getattr(self, name))
            if n < 0 or got != shape:
                raise ValueError(f"GaitCorpus.{name} has shape {got}, expected {shape} (n cycles, "
                                 f"{N_SAMPLES} phase samples, {N_JOINTS} joints {GAIT_JOINTS})")
        for name in ("cycles_rad", "period_s", "speed_mps", "leg_length_m"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"GaitCorpus.{name} contains NaN or inf")
        if np.any(self.period_s <= 0) or np.any(self.leg_length_m <= 0):
            raise ValueError("GaitCorpus.period_s and leg_length_m must be positive")
        for key in ("source", "synthetic"):
            if key not in self.metadata:
                raise ValueError(f"GaitCorpus.metadata lacks the key {key!r}")

    def __len__(self) -> int:
        return int(self.cycles_rad.shape[0])

    @property
    def subjects(self) -> list[str]:
        return sorted(set(self.subject.tolist()))

    def select(self, mask) -> "GaitCorpus":
        mask = np.asarray(mask)
        return dataclasses.replace(
            self, **{f: getattr(self, f)[mask] for f in
                     ("cycles_rad", "period_s", "speed_mps", "leg_length_m", "subject", "trial")})

    def save(self, path) -> Path:
        """Write atomically (temporary file, then rename)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(
            tmp,
            cycles_rad=self.cycles_rad.astype(np.float32), period_s=self.period_s.astype(np.float32),
            speed_mps=self.speed_mps.astype(np.float32), leg_length_m=self.leg_length_m.astype(np.float32),
            subject=np.asarray(self.subject, dtype=str), trial=np.asarray(self.trial, dtype=str),
            metadata=np.asarray(json.dumps(self.metadata)))
        tmp.replace(path)
        return path

    @classmethod
    def load(cls, path) -> "GaitCorpus":
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"gait corpus file {str(path)!r} does not exist")
        try:
            with np.load(path, allow_pickle=False) as z:
                fields = {k: z[k] for k in z.files}
        except Exception as e:  # not an npz, truncated, ...
            raise ValueError(f"{str(path)!r} is not a gait corpus .npz file: {e}") from e
        missing = {"cycles_rad", "period_s", "speed_mps", "leg_length_m", "subject", "trial", "metadata"} - set(fields)
        if missing:
            raise ValueError(f"gait corpus {str(path)!r} lacks the arrays {sorted(missing)}")
        return cls(cycles_rad=fields["cycles_rad"], period_s=fields["period_s"], speed_mps=fields["speed_mps"],
                   leg_length_m=fields["leg_length_m"], subject=fields["subject"], trial=fields["trial"],
                   metadata=json.loads(str(fields["metadata"])))
