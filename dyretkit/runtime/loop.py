"""The fixed-rate control loop.

Lockstep (a simulator that advances one period per send): ticks run back to back, the tick time is
k * period of simulated time, and an "overrun" is a tick whose compute exceeded the budget (what would
have missed its deadline in real time). Real time: deadlines are t0 + k * period on the monotonic
clock; the loop sleeps to each deadline. A late tick is run once at the current time and the missed
deadlines are skipped (counted), never replayed: a stall cannot send a burst of stale setpoints.
`BackgroundLoop` runs one in a thread of its own.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dyretkit.clock import now_ns

SPIN_NS = 200_000  # sleep to 0.2 ms before a deadline, then spin (time.sleep overshoots by ~0.1 ms)


EXACT_SAMPLES = 1 << 15  # per statistic: 5.5 min at 100 Hz kept exactly, then folded into the histogram
SUB_BITS = 7  # histogram buckets: 128 per power of two, a bucket at most 1/128 (0.8 %) of its value wide
_SUB = 1 << SUB_BITS
_BUCKETS = (64 - SUB_BITS) * _SUB + 2 * _SUB  # enough for any int64 duration in ns


def _bucket_index(x: np.ndarray) -> np.ndarray:
    """Values < 256 ns have a bucket each; above, (power of two, top 7 bits below the leading one)."""
    x = np.clip(np.asarray(x, dtype=np.int64), 0, None)
    shift = np.maximum(np.floor(np.log2(np.maximum(x, 1))).astype(np.int64) - SUB_BITS, 0)
    # log2 of a large int as a float can land one power of two off: move such a value to the bucket it fits
    shift = np.where((x >> shift) >= 2 * _SUB, shift + 1, shift)
    shift = np.where((shift > 0) & ((x >> shift) < _SUB), shift - 1, shift)
    return np.where(x < 2 * _SUB, x, shift * _SUB + (x >> shift))


def _bucket_mid(idx: int) -> float:
    if idx < 2 * _SUB:
        return float(idx)
    shift = idx // _SUB - 1
    return float(((idx - shift * _SUB) << shift) + ((1 << shift) - 1) / 2)


class TimingSamples:
    """One timing statistic of a loop that may run for days: the samples exactly up to EXACT_SAMPLES (a
    normal `dyret run` reports exactly what it did before), then a log-bucketed histogram with exact
    counts, sum and maximum: the mean and max stay exact, percentiles within half a bucket (0.4 %).
    Memory is bounded by EXACT_SAMPLES plus the fixed histogram, whatever the run's length.

    `samples` is the exact window (the runtime benchmark clears and reads it); appending is the per-tick
    cost, a list append, as before; the fold (numpy, about a millisecond) happens once per EXACT_SAMPLES."""

    def __init__(self) -> None:
        self.samples: list[int] = []
        self.hist: np.ndarray | None = None  # counts per bucket of the folded samples
        self.folded = 0
        self.folded_sum = 0
        self.folded_max = 0

    def append(self, x: int) -> None:
        self.samples.append(x)
        if len(self.samples) >= EXACT_SAMPLES:
            self._fold()

    def _fold(self) -> None:
        a = np.asarray(self.samples, dtype=np.int64)
        if self.hist is None:
            self.hist = np.zeros(_BUCKETS, dtype=np.int64)
        self.hist += np.bincount(_bucket_index(a), minlength=_BUCKETS)
        self.folded += len(a)
        self.folded_sum += int(a.sum())
        self.folded_max = max(self.folded_max, int(a.max()))
        self.samples.clear()

    def __len__(self) -> int:
        return self.folded + len(self.samples)

    def __getitem__(self, index):
        """The exact window (the samples since the last fold)."""
        return self.samples[index]

    def clear(self) -> None:
        self.__init__()

    @property
    def exact(self) -> bool:
        return self.hist is None

    def summary_us(self, p: float = 99.0) -> tuple[float, float, float]:
        """(mean, p-th percentile, max) in microseconds; zeros before the first sample."""
        if self.exact:
            c = np.array(self.samples or [0], dtype=np.float64) / 1e3
            return float(c.mean()), float(np.percentile(c, p)), float(c.max())
        hist = self.hist.copy()
        if self.samples:
            hist += np.bincount(_bucket_index(np.asarray(self.samples)), minlength=_BUCKETS)
        n = len(self)
        total = self.folded_sum + sum(self.samples)
        top = max(self.folded_max, max(self.samples, default=0))
        rank = round(p / 100 * (n - 1))  # the sample np.percentile would sit on, to the nearest
        idx = int(np.searchsorted(np.cumsum(hist), rank + 1))
        return total / n / 1e3, min(_bucket_mid(idx), top) / 1e3, top / 1e3


@dataclass
class LoopStats:
    period_ns: int
    ticks: int = 0
    overruns: int = 0
    skipped: int = 0
    compute_ns: TimingSamples = field(default_factory=TimingSamples)
    jitter_ns: TimingSamples = field(default_factory=TimingSamples)

    def to_dict(self) -> dict:
        c_mean, c_p99, c_max = self.compute_ns.summary_us()
        j_mean, j_p99, j_max = self.jitter_ns.summary_us()
        doc = {
            "ticks": self.ticks,
            "period_us": self.period_ns / 1e3,
            "overruns": self.overruns,
            "skipped_ticks": self.skipped,
            "compute_mean_us": c_mean,
            "compute_p99_us": c_p99,
            "compute_max_us": c_max,
            "jitter_mean_us": j_mean,
            "jitter_p99_us": j_p99,
            "jitter_max_us": j_max,
        }
        if not self.compute_ns.exact:  # only a run longer than EXACT_SAMPLES ticks says so
            doc["percentiles"] = f"histogram, within {50 / _SUB:.1f} % (over {EXACT_SAMPLES} ticks)"
        return doc


class ControlLoop:
    """Drives `tick(t_ns, dt_s) -> compute_ns` at a fixed rate; `before(t_rel_s)` runs first each tick."""

    def __init__(self, tick: Callable[[int, float], int], period_ns: int, lockstep: bool,
                 on_timing: Callable[[int, int, int, bool], None] | None = None,
                 clock: Callable[[], int] = now_ns, sleep: Callable[[float], None] = time.sleep):
        # clock and sleep are parameters so a test can drive real-time mode on a scripted clock:
        # a stall under a loaded CI machine must not decide whether the skip logic is right.
        self.tick = tick
        self._now = clock
        self._sleep = sleep
        self.period_ns = int(period_ns)
        self.lockstep = lockstep
        self.stats = LoopStats(self.period_ns)
        self.on_timing = on_timing
        self._sim_k = 0  # lockstep: ticks since the first run (simulated time continues across runs)

    def now(self) -> int:
        """The loop's clock between ticks: in lockstep the simulated time of the next tick, otherwise the
        monotonic clock the deadlines are on. What a record made outside a tick is stamped with."""
        return self._sim_k * self.period_ns if self.lockstep else self._now()

    def _account(self, t_ns: int, compute: int, jitter: int, overrun: bool) -> None:
        s = self.stats
        s.ticks += 1
        s.compute_ns.append(compute)
        s.jitter_ns.append(jitter)
        if overrun:
            s.overruns += 1
        if self.on_timing is not None:
            self.on_timing(t_ns, self.period_ns, jitter, overrun)

    def run(self, n_ticks: int, before: Callable[[float], None] | None = None,
            until: Callable[[], bool] | None = None, progress=None) -> int:
        """Run `n_ticks` ticks (or until `until()`); returns the ticks run."""
        dt = self.period_ns * 1e-9
        done = 0
        if self.lockstep:
            for i in range(n_ticks):
                if until is not None and until():
                    break
                t = self._sim_k * self.period_ns
                if before is not None:
                    before(i * dt)
                compute = self.tick(t, dt)
                self._sim_k += 1
                self._account(t, compute, 0, compute > self.period_ns)
                done += 1
                if progress is not None:
                    progress.update(1)
            return done
        t0 = self._now()
        k = 0
        last_k = -1
        while k < n_ticks:
            if until is not None and until():
                break
            deadline = t0 + k * self.period_ns
            wait = deadline - self._now()
            if wait > SPIN_NS:
                self._sleep((wait - SPIN_NS) / 1e9)
            while self._now() < deadline:
                pass
            now = self._now()
            late = now - deadline
            missed = min(late // self.period_ns, n_ticks - 1 - k)  # never count deadlines past the end
            if missed > 0:  # skip the deadlines that passed: run once, now
                self.stats.skipped += int(missed)
                k += int(missed)
                late -= missed * self.period_ns
            if before is not None:
                before((now - t0) * 1e-9)
            step = dt if last_k < 0 else (k - last_k) * dt
            compute = self.tick(now, step)
            self._account(now, compute, int(late), missed > 0 or self._now() - deadline > self.period_ns)
            last_k = k
            k += 1
            done += 1
            if progress is not None:
                progress.update(1 + max(0, int(missed)))
        return done


class BackgroundLoop:
    """`loop` in a daemon thread until `stop()`: the high-level controller then only calls `command`, from
    any thread (the runtime's lock orders it with the ticks)."""

    def __init__(self, loop: ControlLoop, name: str = "dyret-runtime"):
        self.loop = loop
        self.name = name
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    @property
    def running(self) -> bool:
        return self._thread is not None

    def start(self) -> None:
        if self._thread is not None:
            return
        self._stop.clear()

        def body() -> None:
            while not self._stop.is_set():
                self.loop.run(1_000_000, until=self._stop.is_set)

        self._thread = threading.Thread(target=body, name=self.name, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._thread = None
