"""A wall-clock budget for training (``train.py --time-limit-s``), checked in Python between jitted updates.

Batch systems and shared machines cut a process at a fixed time; a run cut mid-update loses everything since
its last periodic checkpoint. With a budget the trainer instead predicts, after each update, whether one more
update and the checkpoint after it would still end within the limit; when not, it writes a checkpoint of the
update just finished and stops (``trainer.TimeLimitReached``), so ``train.py --resume RUN_DIR`` continues from
exactly there. The compiled update is unchanged: only the Python loop around it reads the clock.

The predictions are the durations seen so far in this process, read from the budget's own clock: an update
costs what the slowest update of the running program after its first did (the first update, which includes
compilation, stands in until there is one), a checkpoint what the slowest save did (0 before the first save),
and starting a further program of a population (building, compiling, first update) what the slowest start did.
The first program always starts and makes at least one update, however little time is left: every process
makes progress. Nothing after training (the curve plot, the process exit) is predicted: leave a margin for it in
the limit.
"""

from __future__ import annotations

import math
import time
from typing import Callable


class TimeBudget:
    """``limit_s`` seconds of wall time counted from ``start_s`` (a reading of ``clock``, in seconds; default:
    now). The trainer calls the ``*_starts`` / ``*_ends`` methods around what it times."""

    def __init__(self, limit_s: float, start_s: float | None = None, clock: Callable[[], float] = time.perf_counter):
        try:
            limit = float(limit_s)
        except (TypeError, ValueError):
            limit = math.nan
        if not (math.isfinite(limit) and limit > 0):
            raise ValueError(f"time limit {limit_s!r} s: expected a positive, finite number of seconds")
        self.limit_s = limit
        self.clock = clock
        self.start_s = clock() if start_s is None else float(start_s)
        self.update_s = 0.0    # the predicted duration of the next update
        self.save_s = 0.0      # the slowest checkpoint save so far
        self.startup_s = 0.0   # the slowest program start so far: program_starts() to its first update's end
        self.programs_started = 0
        self._program_updates = 0
        self._steady_update_s = 0.0
        self._program_t0 = self._update_t0 = self._save_t0 = None

    def elapsed_s(self) -> float:
        return self.clock() - self.start_s

    def left_s(self) -> float:
        return self.limit_s - self.elapsed_s()

    def allows_update(self) -> bool:
        """Whether one more update and a checkpoint after it are predicted to end within the limit."""
        return self.left_s() >= self.update_s + self.save_s

    def allows_start(self) -> bool:
        """Whether a further training program (build, compile, first update, checkpoint) is predicted to end
        within the limit. The first program always starts (see the module's docstring)."""
        return self.programs_started == 0 or self.left_s() > self.startup_s + self.save_s

    def program_starts(self) -> None:
        """A training program starts: its updates' durations replace the previous program's."""
        self.programs_started += 1
        self._program_updates = 0
        self._steady_update_s = 0.0
        self._program_t0 = self.clock()

    def update_starts(self) -> None:
        self._update_t0 = self.clock()

    def update_ends(self) -> None:
        """The update begun by ``update_starts`` is done (its results fetched to the host)."""
        now = self.clock()
        seconds = now - self._update_t0
        self._program_updates += 1
        if self._program_updates == 1:   # compilation included
            self.update_s = seconds
            self.startup_s = max(self.startup_s, now - self._program_t0)
        else:
            self._steady_update_s = max(self._steady_update_s, seconds)
            self.update_s = self._steady_update_s

    def save_starts(self) -> None:
        self._save_t0 = self.clock()

    def save_ends(self) -> None:
        self.save_s = max(self.save_s, self.clock() - self._save_t0)

    def describe(self) -> str:
        """The state of the budget, for the log line of a stop."""
        return (f"{self.elapsed_s():.1f} s of the {self.limit_s:g} s limit used; next update predicted "
                f"{self.update_s:.2f} s, checkpoint {self.save_s:.2f} s")
