"""The report's accounts are kept by a recorder (runtime/report.py `ReportSink`) fed the same calls as the
run's log (runtime/recording.py `Fanout`): one Protocol, and a failing log never costs the report a count.
No MuJoCo: the sink is driven with the calls a run makes."""

from __future__ import annotations

import numpy as np
from estimate_helpers import estimate_of

from dyretkit.record.null import RECORDER_METHODS, NullRecorder, RecorderLike
from dyretkit.runtime.guard import GuardedRecorder
from dyretkit.runtime.measure import Achieved
from dyretkit.runtime.recording import Fanout
from dyretkit.runtime.report import ReportSink, Segments


def _sink(t0: int | None = 0, settle_s: float = 0.0, keep: int = 1000) -> ReportSink:
    return ReportSink(settle_s, Achieved(4), lambda: t0, keep)


def _body(t_ns: int, yaw: float, speed: float):
    q = np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])
    return estimate_of(q, 0.3, t_ns=t_ns, velocity=(speed, 0.0, 0.0))


def test_every_recorder_satisfies_the_one_protocol_and_the_method_list_comes_from_it():
    for rec in (NullRecorder(), _sink(), Fanout(), GuardedRecorder(NullRecorder(), lambda m, r: None)):
        assert isinstance(rec, RecorderLike)
    protocol = [n for n in vars(RecorderLike) if not n.startswith("_") and callable(getattr(RecorderLike, n))]
    assert list(RECORDER_METHODS) == [n for n in protocol if n != "close"]


def test_a_segment_begins_with_a_new_value_or_label_and_keeps_what_happened_in_it():
    sink = _sink()
    assert sink.command_given(0, 0.05, 0.0, "a", "standing", None)
    assert not sink.command_given(10_000_000, 0.05, 0.0, "a", "standing", None)  # the same command again
    assert sink.command_given(2_000_000_000, 0.05, 0.0, "b", "walking", "p1")  # a new label
    assert sink.command_given(3_000_000_000, 0.1, 0.0, "b", "walking", "p1")  # a new value
    seg, t = sink.segments[-1], 3_100_000_000
    assert (seg.index, seg.t_start_s, seg.primitives, seg.states) == (2, 3.0, ["p1"], ["walking"])
    sink.switch(t, "p1", "p2", {"distance": 0.01, "saturated": False})
    sink.switch(t, "p2", "rest", {"reason": "stop command"})  # a fade to rest is not a switch
    sink.switch(t, None, "p3", {"distance": 0.0, "saturated": False})  # a start from rest is not either
    sink.event(t, "state", {"from": "walking", "to": "stopping", "reason": "stop command"})
    sink.event(t, "command_timeout", {"age_s": 0.51})
    sink.event(t, "clamp", {"kind": "rate", "joints": ["fl_j0", "fr_j0"]})
    sink.event(t, "fall", {"z": 0.05})
    sink.loop_timing(t, 10_000_000, 0, True)
    sink.loop_timing(t, 10_000_000, 0, False)
    d = sink.segments[-1].to_dict()
    assert (d["switches"], d["primitives"], d["states"]) == (1, ["p1", "p2", "p3"], ["walking", "stopping"])
    assert (d["command_timeouts"], d["clamps"], d["falls"], d["overruns"]) == (1, {"rate": 2}, 1, 1)
    assert (sink.switches, sink.falls) == (1, 1)
    assert sink.events == {"state": 1, "command_timeout": 1, "clamp": 1, "fall": 1}


def test_before_the_first_tick_a_segment_starts_at_zero_and_nothing_is_measured():
    sink = _sink(t0=None)
    sink.command_given(5_000_000_000, 0.05, 0.0, "", "disarmed", None)
    assert sink.segments[-1].t_start_s == 0.0
    sink.setpoints(0, np.zeros(12))
    assert sink.segments[-1].to_dict()["measured_ticks"] == 0


def test_each_tick_adds_the_achieved_measure_to_the_segment_once_it_is_valid():
    sink = _sink(t0=1_000_000_000)
    sink.command_given(1_000_000_000, 0.1, 0.0, "x", "walking", "p")
    for k in range(8):
        t = 1_000_000_000 + k * 10_000_000
        sink.measure.update(_body(t, 0.0, 0.1))
        sink.setpoints(t, np.zeros(12))
    d = sink.segments[-1].to_dict()
    assert d["measured_ticks"] == 7  # the first body gives no turn rate yet
    assert abs(d["achieved_speed"] - 0.1) < 1e-12 and d["rmse_speed"] < 1e-12
    assert d["t_end_s"] == 0.07


def test_rejections_and_uncounted_events_are_counted_where_the_report_reads_them():
    sink = _sink()
    sink.event(0, "command_rejected", {"error": "bool"})
    sink.event(0, "command_rejected", {"speed": "nan"})
    sink.count("notice_failed")
    assert sink.commands_rejected == 2 and sink.events == {"command_rejected": 2, "notice_failed": 1}
    assert sink.logging_stopped(2_500_000_000) == 2.5 and sink.logging_stopped_s == 2.5
    assert sink.events["logging_stopped"] == 1


def test_a_failing_log_stops_logging_but_the_report_keeps_counting():
    class Full(NullRecorder):
        calls = 0

        def event(self, t_ns: int, kind: str, info: dict) -> None:
            Full.calls += 1
            raise OSError(28, "No space left on device")

    failures: list[tuple[str, str]] = []
    sink = _sink()
    out = Fanout(sink, GuardedRecorder(Full(), lambda method, reason: failures.append((method, reason))))
    for _ in range(3):
        out.event(0, "fall", {"z": 0.0})
    assert sink.falls == 3 and sink.events == {"fall": 3}
    assert Full.calls == 1 and failures == [("event", "OSError: [Errno 28] No space left on device")]


def test_the_fanout_calls_every_recorder_in_order():
    seen: list[str] = []

    class Tape(NullRecorder):
        def __init__(self, name: str):
            self.name = name

        def switch(self, t_ns: int, from_id: str | None, to_id: str, info: dict) -> None:
            seen.append(f"{self.name}:{from_id}->{to_id}")

    Fanout(Tape("a"), Tape("b")).switch(0, "p1", "p2", {})
    assert seen == ["a:p1->p2", "b:p1->p2"]


def test_a_bounded_segment_list_reports_the_kept_ones_and_counts_the_dropped():
    sink = _sink(keep=2)
    for k in range(5):
        sink.command_given(k * 1_000_000_000, 0.01 * k, 0.0, "", "walking", None)
    rep = sink.segment_report()
    assert [s["index"] for s in rep["segments"]] == [3, 4] and rep["segments_dropped"] == 3
    assert "segments_dropped" not in _sink().segment_report()
    assert isinstance(sink.segments, Segments) and sink.segments.count == 5
