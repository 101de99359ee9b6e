"""Per command segment: commanded vs achieved, and everything that happened in the segment.

Achieved speed and turn rate are the mean of the instantaneous values (the evaluator's descriptor
definition) over the segment from `settle_s` after its start, so the switch's cross-fade and the
first step are not counted. RMSE is of the one-period moving average against the command over the
same span: the gait's within-cycle oscillation is not tracking error.

`ReportSink` keeps these accounts. It is a recorder (`record.null.RecorderLike`): the runtime hands it
the same calls as the run's log (`runtime.recording.Fanout`), so what the report counts is what the log
holds, and the runtime itself keeps no tallies.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dyretkit.record.null import NullRecorder
from dyretkit.runtime.measure import Achieved
from dyretkit.userdata import printable

KEEP_SEGMENTS = 1000  # whole segments a report keeps: a script has tens; a served robot makes 20 a second
SEGMENT_KEYS = ("commanded_speed", "achieved_speed", "commanded_turn_rate", "achieved_turn_rate")


@dataclass
class Segment:
    """One command's span of the run: what was asked, what was achieved, and what happened meanwhile."""

    index: int
    label: str
    t_start_s: float
    commanded_speed: float
    commanded_turn_rate: float
    settle_s: float
    t_end_s: float = 0.0
    n: int = 0
    sum_speed: float = 0.0
    sum_turn: float = 0.0
    sq_speed: float = 0.0
    sq_turn: float = 0.0
    n_ma: int = 0
    primitives: list[str] = field(default_factory=list)
    switches: int = 0
    falls: int = 0
    clamps: dict[str, int] = field(default_factory=dict)
    overruns: int = 0
    saturated: bool = False
    timeouts: int = 0
    states: list[str] = field(default_factory=list)

    def add(self, t_s: float, speed: float, turn: float, ma_speed: float | None, ma_turn: float | None) -> None:
        """One tick's achieved values; counted only after `settle_s`, so a start's fade is not tracking."""
        self.t_end_s = t_s
        if t_s - self.t_start_s < self.settle_s:
            return
        self.n += 1
        self.sum_speed += speed
        self.sum_turn += turn
        if ma_speed is not None and ma_turn is not None:
            self.n_ma += 1
            ds, dw = ma_speed - self.commanded_speed, ma_turn - self.commanded_turn_rate
            self.sq_speed += ds * ds  # not ** 2: a 1e154 command must give inf, not OverflowError
            self.sq_turn += dw * dw

    def use(self, primitive_id: str | None) -> None:
        """A primitive walked in this segment (each listed once, in the order first used)."""
        if primitive_id is not None and primitive_id not in self.primitives:
            self.primitives.append(primitive_id)

    def state(self, name: str) -> None:
        """A state the runtime was in during the segment (consecutive repeats collapse)."""
        if not self.states or self.states[-1] != name:
            self.states.append(name)

    def to_dict(self) -> dict:
        """The segment as the report's JSON has it (NaN where too short to measure; json_report nulls it)."""
        nan = float("nan")
        a_speed = self.sum_speed / self.n if self.n else nan
        a_turn = self.sum_turn / self.n if self.n else nan
        return {
            "index": self.index,
            "label": self.label,
            "t_start_s": round(self.t_start_s, 6),
            "t_end_s": round(self.t_end_s, 6),
            "commanded_speed": self.commanded_speed,
            "achieved_speed": a_speed,
            "commanded_turn_rate": self.commanded_turn_rate,
            "achieved_turn_rate": a_turn,
            "error_speed": a_speed - self.commanded_speed,
            "error_turn_rate": a_turn - self.commanded_turn_rate,
            "rmse_speed": math.sqrt(self.sq_speed / self.n_ma) if self.n_ma else nan,
            "rmse_turn_rate": math.sqrt(self.sq_turn / self.n_ma) if self.n_ma else nan,
            "measured_ticks": self.n,
            "primitives": list(self.primitives),
            "switches": self.switches,
            "falls": self.falls,
            "clamps": dict(self.clamps),
            "overruns": self.overruns,
            "saturated": self.saturated,
            "command_timeouts": self.timeouts,
            "states": list(self.states),
        }


def _json_safe(x: Any) -> Any:
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_json_safe(v) for v in x]
    return x


def tracking_summary(segments: list[dict]) -> dict:
    """Mean absolute error over the segments (stops included: standing still is a command too)."""
    es = [abs(s["error_speed"]) for s in segments if s["achieved_speed"] == s["achieved_speed"]]
    et = [abs(s["error_turn_rate"]) for s in segments if s["achieved_turn_rate"] == s["achieved_turn_rate"]]
    return {
        "mean_abs_error_speed": sum(es) / len(es) if es else float("nan"),
        "mean_abs_error_turn_rate": sum(et) / len(et) if et else float("nan"),
        "max_abs_error_speed": max(es) if es else float("nan"),
        "max_abs_error_turn_rate": max(et) if et else float("nan"),
    }


class Segments:
    """The runtime's command segments, bounded: every segment is counted, the newest `keep` are kept whole.

    A served robot gets a new segment for each new value a remote sender publishes (Nav2 at 20 Hz: 72 000
    an hour, about a kilobyte each). The tracking summary must still cover all of them, so a segment that
    drops out of the window leaves its absolute errors in running sums and maxima (`tracking`); a run with
    fewer than `keep` segments reports exactly what it did before (the same function over the same list).
    """

    def __init__(self, keep: int = KEEP_SEGMENTS) -> None:
        self.keep = keep
        self._kept: deque[Segment] = deque()
        self.count = 0  # every segment ever started: the next one's index
        self.dropped = 0
        # per axis: the dropped segments' sum of absolute errors, their count, their maximum
        self._err: dict[str, list[float]] = {"speed": [0.0, 0, float("-inf")],
                                             "turn_rate": [0.0, 0, float("-inf")]}

    def append(self, seg: Segment) -> None:
        """Keep `seg`; the oldest kept one, if over `keep`, leaves its errors in the running sums."""
        self._kept.append(seg)
        self.count += 1
        if len(self._kept) > self.keep:
            old = self._kept.popleft().to_dict()
            self.dropped += 1
            for axis, acc in self._err.items():
                if old[f"achieved_{axis}"] == old[f"achieved_{axis}"]:  # NaN: too short to measure
                    e = abs(old[f"error_{axis}"])
                    acc[0] += e
                    acc[1] += 1
                    acc[2] = max(acc[2], e)

    def __len__(self) -> int:
        return len(self._kept)

    @property
    def newest(self) -> Segment | None:
        """The segment the runtime is in (the last begun; None before the first command)."""
        return self._kept[-1] if self._kept else None

    def __iter__(self) -> Iterator[Segment]:
        return iter(self._kept)

    def __getitem__(self, index: int) -> Segment:
        return self._kept[index]

    def to_dicts(self) -> list[dict]:
        """The kept segments as the report's rows; the dropped ones survive only in `tracking`'s running sums."""
        return [s.to_dict() for s in self._kept]

    def tracking(self, segs: list[dict]) -> dict:
        """`tracking_summary` over every segment: `segs` (the kept ones, as dicts) and the dropped ones."""
        if not self.dropped:
            return tracking_summary(segs)
        out: dict[str, float] = {}
        for axis, (total, n, top) in self._err.items():
            errs = [abs(s[f"error_{axis}"]) for s in segs if s[f"achieved_{axis}"] == s[f"achieved_{axis}"]]
            n_all = n + len(errs)
            out[f"mean_abs_error_{axis}"] = (total + sum(errs)) / n_all if n_all else float("nan")
            out[f"max_abs_error_{axis}"] = max([top, *errs]) if n_all else float("nan")
        return {k: out[k] for k in ("mean_abs_error_speed", "mean_abs_error_turn_rate", "max_abs_error_speed",
                                    "max_abs_error_turn_rate")}


class ReportSink(NullRecorder):
    """The run report's accounts, kept from the records the runtime makes (docs/runtime.md, "Report"):
    per-command segments, falls, switches between primitives, event counts, when logging stopped.

    Besides the recorder calls it takes `command_given` (a segment begins with a new command value or label,
    which the log's `command` record does not carry) and `count` (an event the runtime does not log).
    `origin()` is the run's first tick time (None before it): segment times are seconds from it.
    `achieved` is the runtime's measure: each tick (its `setpoints` record) adds its value to the segment."""

    def __init__(self, settle_s: float, achieved: Achieved, origin: Callable[[], int | None],
                 keep: int = KEEP_SEGMENTS) -> None:
        self.settle_s = settle_s
        self.measure = achieved  # not `achieved`: that is the recorder method of the same name
        self._origin = origin
        self.segments = Segments(keep)  # bounded: the newest kept whole, every one counted
        self.events: dict[str, int] = {}
        self.falls = 0
        self.switches = 0
        self.logging_stopped_s: float | None = None

    @property
    def commands_rejected(self) -> int:
        """How many commands the runtime refused (not a finite number), for the report's summary."""
        return self.events.get("command_rejected", 0)

    def _since_origin_s(self, t_ns: int) -> float:
        t0 = self._origin()
        return 0.0 if t0 is None else max(0.0, (t_ns - t0) / 1e9)

    def command_given(self, t_ns: int, speed: float, turn_rate: float, label: str, state: str,
                      primitive: str | None) -> bool:
        """Begin a segment if this command differs from the newest one (value or label); True if it did."""
        if self.segments:
            seg = self.segments[-1]
            if (seg.commanded_speed, seg.commanded_turn_rate, seg.label) == (speed, turn_rate, label):
                return False
        t = self._since_origin_s(t_ns)
        seg = Segment(self.segments.count, label, t, speed, turn_rate, self.settle_s, t_end_s=t)
        seg.use(primitive)
        seg.state(state)
        self.segments.append(seg)
        return True

    def count(self, kind: str) -> None:
        """Count one event the runtime does not log as a record of its own (a failed notice, logging
        stopping)."""
        self.events[kind] = self.events.get(kind, 0) + 1

    def logging_stopped(self, t_ns: int) -> float:
        """The guard stopped the log at `t_ns`: when, in seconds from the first tick."""
        t0 = self._origin()
        self.logging_stopped_s = 0.0 if t0 is None else (t_ns - t0) / 1e9
        self.count("logging_stopped")
        return self.logging_stopped_s

    # -- the recorder calls it keeps accounts of ---------------------------------------------------------
    def event(self, t_ns: int, kind: str, info: dict) -> None:
        self.count(kind)
        seg = self.segments[-1] if self.segments else None
        if kind == "fall":
            self.falls += 1
            if seg is not None:
                seg.falls += 1
        elif seg is None:
            return
        elif kind == "state":
            seg.state(info["to"])
        elif kind == "command_timeout":
            seg.timeouts += 1
        elif kind == "clamp":
            seg.clamps[info["kind"]] = seg.clamps.get(info["kind"], 0) + len(info["joints"])

    def switch(self, t_ns: int, from_id: str | None, to_id: str, info: dict) -> None:
        """A fade to rest (stop, timeout, fault) records its `reason`; a switch between primitives records
        the selection instead, and only that counts as a switch and puts the primitive in the segment."""
        if "reason" in info:
            return
        seg = self.segments[-1] if self.segments else None
        if from_id is not None:
            self.switches += 1
            if seg is not None:
                seg.switches += 1
        if seg is not None:
            seg.use(to_id)

    def setpoints(self, t_ns: int, position: np.ndarray) -> None:
        """Once per tick: the achieved measure's value goes into the segment."""
        a = self.measure
        if not a.valid:
            return
        seg = self.segments.newest
        t0 = self._origin()
        if seg is not None and t0 is not None:
            full = a.full
            seg.add((t_ns - t0) / 1e9, a.speed, a.turn_rate, a.mean_speed if full else None,
                    a.mean_turn_rate if full else None)

    def loop_timing(self, t_ns: int, period_ns: int, jitter_ns: int, overrun: bool) -> None:
        if overrun and self.segments:
            self.segments[-1].overruns += 1

    # -- the report's part -------------------------------------------------------------------------------
    def segment_report(self) -> dict:
        """The segments kept, the tracking summary over all of them, and how many were not kept."""
        segs = self.segments.to_dicts()
        return {"segments": segs, "tracking": self.segments.tracking(segs),
                **({"segments_dropped": self.segments.dropped} if self.segments.dropped else {})}


def json_report(doc: dict) -> dict:
    """NaN (a segment too short to measure) becomes null, so the output is strict JSON."""
    return _json_safe(doc)


def format_text(doc: dict) -> str:
    """The report as the table `dyret run` prints: one line per segment, units in the header."""
    lines = [f"library {printable(doc['library']['name'], 60)} {printable(doc['library']['version'], 30)} "
             f"({doc['library']['primitives']} "
             f"primitives), bus {doc['bus']}, {doc['rate_hz']:g} Hz, "
             f"{'adaptive' if doc.get('adapt') else 'closed' if doc['closed_loop'] else 'open'} loop, "
             f"{doc['duration_s']:.1f} s"]
    lines.append(f"{'#':>2} {'label':<12} {'cmd v':>7} {'got v':>7} {'rmse':>6} {'cmd w':>7} {'got w':>7} "
                 f"{'rmse':>6} {'prims':>5} {'sw':>3} {'falls':>5} {'clamps':>6}")
    lines.append(f"{'':>2} {'units':<12} {'m/s':>7} {'m/s':>7} {'m/s':>6} {'rad/s':>7} {'rad/s':>7} "
                 f"{'rad/s':>6} {'count':>5} {'n':>3} {'n':>5} {'n':>6}")

    def f(x, w=7, p=3):
        return f"{'-':>{w}}" if x is None or x != x else f"{x:>{w}.{p}f}"

    for s in doc["segments"]:
        lines.append(f"{s['index']:>2} {printable(s['label'], 12):<12} {f(s['commanded_speed'])} {f(s['achieved_speed'])} "
                     f"{f(s['rmse_speed'], 6)} {f(s['commanded_turn_rate'])} {f(s['achieved_turn_rate'])} "
                     f"{f(s['rmse_turn_rate'], 6)} {len(s['primitives']):>5} {s['switches']:>3} "
                     f"{s['falls']:>5} {sum(s['clamps'].values()):>6}{'  saturated' if s['saturated'] else ''}")
    if doc.get("segments_dropped"):
        lines.append(f"   ({doc['segments_dropped']} earlier segments not listed; the summary covers them)")
    t = doc["tracking"]
    lines.append(f"mean |error|: speed {f(t['mean_abs_error_speed'], 0)} m/s, turn rate "
                 f"{f(t['mean_abs_error_turn_rate'], 0)} rad/s; falls {doc['falls']}, switches {doc['switches']}, "
                 f"clamps {doc['clamps']}, overruns {doc['loop']['overruns']}")
    lp = doc["loop"]
    lines.append(f"loop: {lp['ticks']} ticks, compute mean {lp['compute_mean_us']:.0f} us, "
                 f"p99 {lp['compute_p99_us']:.0f} us, max {lp['compute_max_us']:.0f} us "
                 f"(budget {1e6 / doc['rate_hz']:.0f} us), jitter max {lp['jitter_max_us']:.0f} us")
    reason = doc.get("final_reason")
    lines.append(f"final state: {doc['final_state']}" + (f" ({printable(reason, 300)})" if reason else ""))
    logging = doc.get("logging") or {}
    if logging.get("error"):
        lines.append(f"logging stopped at {logging['stopped_at_s']:.2f} s: {printable(logging['error'], 200)}")
    return "\n".join(lines)
