"""The adaptation file is a prior, never a command (issue 24, docs/decisions/0002-adaptation-file-trust.md):
one run per file, a stance the robot does not confirm is discarded, bounds are levelling's own, the file
always carries its checksum and no key is silently dropped; and the numbers that guard the learning
(`MAX_RESIDUAL`, the trust region) are pinned by what they do, not by reading them."""

from __future__ import annotations

import hashlib
import json
import os
import re
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from dyretkit.cli import main
from dyretkit.errors import UserError
from dyretkit.library.loader import load_library
from dyretkit.runtime.adaptation import Adaptation
from dyretkit.runtime.selection import Selector

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "primitives" / "dyret-default"
DEMO = ROOT / "sim" / "scripts" / "demo.yaml"


@pytest.fixture(scope="module")
def lib():
    return load_library(SHIPPED)


def _fresh(lib) -> Adaptation:
    return Adaptation.for_selector(Selector(lib))


def _resigned(body: dict) -> str:
    """What an attacker with the file does: change it, then recompute the plain sha256 over the canonical
    JSON (written here from the format's description, not with dyretkit's own helper)."""
    body = {k: v for k, v in body.items() if k != "sha256"}
    canonical = json.dumps(body, sort_keys=True, separators=(",", ":")).encode()
    return json.dumps({**body, "sha256": hashlib.sha256(canonical).hexdigest()})


def _one_line_refusal(capsys, argv: list[str]) -> str:
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def _run_args(f: Path, *more: str) -> list[str]:
    return ["run", "--adapt", "--adaptation", str(f), "--speed", "0.05", "--duration", "1", "--quiet", *more]


# -- one run per file -----------------------------------------------------------------------------------
def _cli(*argv: str, **kw) -> subprocess.Popen:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen([sys.executable, "-m", "dyretkit.cli", *argv], cwd=ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)


def _wait_for_line(p: subprocess.Popen, words: str, timeout_s: float) -> str:
    """Read `p`'s stderr until a line holding `words` (the run has started and holds the file)."""
    assert p.stderr is not None
    deadline = time.monotonic() + timeout_s
    seen = []
    while time.monotonic() < deadline:
        ready, _, _ = select.select([p.stderr], [], [], 0.5)
        if ready:
            line = p.stderr.readline()
            if not line:
                break
            seen.append(line)
            if words in line:
                return line
    raise AssertionError(f"no {words!r} from the first run within {timeout_s} s: {''.join(seen)[-2000:]}")


@pytest.mark.realtime
def test_a_second_run_on_the_same_file_is_refused_in_one_line_and_the_first_keeps_its_learning(lib, tmp_path):
    """Two real processes. Both exited 0 and the file kept the last writer's samples (issue 24, break 4):
    the second is now refused at once, exit 2, one line, and the first run's learning is saved whole.
    Once the first has ended the file is free, and a third run adds to it. The first is stopped by SIGTERM,
    as a launcher stops it (it used to die without a ramp and save nothing): it ramps to rest, saves, exits
    130 with one line saying so. Its script is long, so however slowly the second starts, the first is
    still running then."""
    f = tmp_path / "robot.json"
    first = _cli("run", "--adapt", "--realtime", "--speed", "0.05", "--duration", "600", "--quiet",
                 "--adaptation", str(f))
    try:
        _wait_for_line(first, "levelled after", 120)  # it is running: it took the file before the bus opened
        walking_from = time.monotonic()
        second = subprocess.run([sys.executable, "-m", "dyretkit.cli", *_run_args(f)], cwd=ROOT, text=True,
                                capture_output=True, timeout=120)
        assert first.poll() is None, "the first run ended before the second was tried: the test proves nothing"
        err = second.stderr.strip()
        assert second.returncode == 2 and len(err.splitlines()) == 1, second.stderr
        assert err == (f"dyret: error: {f}: adaptation file is in use by another process "
                       f"(lock {tmp_path / '.robot.json.lock'})")
        assert not f.exists()  # the refused run wrote nothing
        time.sleep(max(0.0, 20.0 - (time.monotonic() - walking_from)))  # 20 s of walking to learn from
        first.send_signal(signal.SIGTERM)
        out, rest = first.communicate(timeout=120)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert first.returncode == 130, rest
    assert re.search(rf"^dyret: interrupted by SIGTERM at [0-9.]+ s: ramped to rest and disarmed, learning saved "
                     rf"to {re.escape(str(f))}$", rest, re.M), rest
    assert "Traceback" not in rest
    a = _fresh(lib)
    a.load(f)
    learned = int(a.gp.count.sum())
    assert learned >= 5  # the first run's 20 s of walking, all of it
    third = subprocess.run([sys.executable, "-m", "dyretkit.cli", *_run_args(f, "--duration", "8")], cwd=ROOT,
                           text=True, capture_output=True, timeout=180)
    assert third.returncode == 0, third.stderr
    b = _fresh(lib)
    b.load(f)
    assert int(b.gp.count.sum()) > learned  # merged into what the first learned, nothing lost


def test_ctrl_c_ends_the_run_ramped_to_rest_with_its_learning_saved(lib, tmp_path, capsys, monkeypatch):
    """Ctrl-C during `dyret run` (lockstep here, in this process) ends the script, not the process: the run
    ramps to rest, saves what it learned and says so, exit 130. It used to unwind from wherever the signal
    landed and save nothing. The signal comes once the robot walks (its first gait switched in), however
    slowly this machine gets there: a fixed wait landed in the arming ramp under load."""
    import threading

    from dyretkit.runtime.runtime import Runtime

    f = tmp_path / "robot.json"
    default = signal.getsignal(signal.SIGINT)
    walking = threading.Event()
    switch = Runtime._switch_to

    def switched(self, *a, **kw):
        walking.set()
        return switch(self, *a, **kw)

    monkeypatch.setattr(Runtime, "_switch_to", switched)

    def ctrl_c() -> None:
        walking.wait(120)
        time.sleep(0.3)  # some walking
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=ctrl_c, daemon=True).start()
    rc = main(["run", "--adapt", "--adaptation", str(f), "--speed", "0.05", "--duration", "3600", "--quiet"])
    out, err = capsys.readouterr()
    assert rc == 130, err
    assert signal.getsignal(signal.SIGINT) is default  # given back
    m = re.search(r"^dyret: interrupted by SIGINT at ([0-9.]+) s: ramped to rest and disarmed, learning saved to (.+)$",
                  err, re.M)
    assert m and m.group(2) == str(f), err
    assert float(m.group(1)) < 3600 and "final state:" in out  # the report, of the part that ran
    a = _fresh(lib)
    a.load(f)  # a whole file, checksum and all


def test_signals_once_the_robot_is_at_rest_wait_for_the_log_and_the_save(lib, tmp_path, capsys, monkeypatch):
    """A launcher's signals (Ctrl-C twice, SIGTERM then SIGTERM again) can come while the stopped run closes
    its log and saves its learning. The handlers went back to Python's with the play, so the signal then
    cut the MCAP's footer and the save short (learning lost; SIGTERM killed the process, exit -15). Here
    two SIGINTs land at the start of each, from the run's own main thread (as the kernel delivers them)."""
    from mcap.reader import make_reader

    from dyretkit.record.recorder import Recorder

    f, log = tmp_path / "robot.json", tmp_path / "log"
    save, close = Adaptation.save, Recorder.close

    def signalled(real):
        def wrapper(*a, **kw):
            signal.raise_signal(signal.SIGINT)
            signal.raise_signal(signal.SIGINT)
            return real(*a, **kw)
        return wrapper

    monkeypatch.setattr(Adaptation, "save", signalled(save))
    monkeypatch.setattr(Recorder, "close", signalled(close))
    default = signal.getsignal(signal.SIGINT)
    rc = main(["run", "--adapt", "--adaptation", str(f), "--log-dir", str(log), "--speed", "0.05",
               "--duration", "2.5", "--quiet"])
    _, err = capsys.readouterr()
    assert rc == 130, err
    assert signal.getsignal(signal.SIGINT) is default
    assert re.search(rf"^dyret: interrupted by SIGINT at 2.50 s: ramped to rest and disarmed, learning saved to "
                     rf"{re.escape(str(f))}$", err, re.M), err
    _fresh(lib).load(f)  # whole, checksum and all
    with open(log / "run.mcap", "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert sum(1 for _ in reader.iter_messages()) == summary.statistics.message_count > 0


def test_a_second_signal_as_the_runtime_closes_still_disarms(lib, tmp_path, capsys, monkeypatch):
    """The runtime's close first waits for adaptation's updates, then ramps to rest, then disarms. Two
    signals as it waits (the second interrupts at once) skipped the disarm: the log's last state was
    starting (into the gait), the bus left armed. Now the robot disarms where it stands, and the log says so."""
    from mcap.reader import make_reader

    log = tmp_path / "log"
    close = Adaptation.close

    def signalled(self):
        signal.raise_signal(signal.SIGINT)
        signal.raise_signal(signal.SIGINT)
        return close(self)

    monkeypatch.setattr(Adaptation, "close", signalled)
    rc = main(["run", "--adapt", "--log-dir", str(log), "--speed", "0.05", "--duration", "2.5", "--quiet"])
    _, err = capsys.readouterr()
    assert rc == 130 and "dyret: interrupted" in err, err
    with open(log / "run.mcap", "rb") as fh:
        # std_msgs/String in CDR: a 4-byte encapsulation header, the length (with its NUL), the text
        states = [json.loads(m.data[8:8 + int.from_bytes(m.data[4:8], "little") - 1])
                  for _, _, m in make_reader(fh).iter_messages(topics=["/events"])]
    states = [e for e in states if e.get("kind") == "state"]
    assert states[-2]["to"] == "starting" and states[-1] == {"kind": "state", "from": "starting", "to": "disarmed",
                                                             "reason": "disarm"}, states


def test_a_signal_while_arming_says_the_robot_was_disarmed_where_it_stood(lib, tmp_path, capsys, monkeypatch):
    """Interrupted as it arms, the robot is disarmed where it stands (the close ramps walks, not the arming
    ramp): the line said "ramped to rest", which it never was."""
    from dyretkit.runtime.runtime import Runtime

    arm = Runtime.arm

    def signalled(self):
        arm(self)
        signal.raise_signal(signal.SIGINT)  # before its first tick

    monkeypatch.setattr(Runtime, "arm", signalled)
    f = tmp_path / "robot.json"
    rc = main(["run", "--adapt", "--adaptation", str(f), "--speed", "0.05", "--duration", "3", "--quiet"])
    out, err = capsys.readouterr()
    assert rc == 130 and "final state: arming" in out, err
    assert re.search(rf"^dyret: interrupted by SIGINT at 0.00 s: disarmed where it stood, still arming, learning "
                     rf"saved to {re.escape(str(f))}$", err, re.M), err
    _fresh(lib).load(f)


def test_the_lock_is_one_per_file_whatever_name_reaches_it_and_is_freed_by_unlock(lib, tmp_path):
    f = tmp_path / "robot.json"
    link = tmp_path / "link.json"
    link.symlink_to(f)
    a, b = _fresh(lib), _fresh(lib)
    a.lock(f)
    with pytest.raises(UserError, match="adaptation file is in use by another process"):
        b.lock(link)  # a symlink to it is the same file
    a.unlock()
    b.lock(link)
    b.unlock()


def test_a_refused_file_is_not_left_locked_in_the_process(lib, tmp_path, capsys):
    """The lock is taken before the file is read; a refused file must free it, or every later command of
    this process on it would be told the file is in use."""
    f = tmp_path / "robot.json"
    f.write_text("not json")
    assert "not an adaptation file" in _one_line_refusal(capsys, _run_args(f))
    f.unlink()
    assert main(_run_args(f)) == 0 and f.exists()
    capsys.readouterr()


# -- the stance is a prior --------------------------------------------------------------------------------
def _stance_file(lib, tmp_path, heights) -> Path:
    doc = _fresh(lib).to_doc()
    doc["stance"] = {"leg_height_mm": dict(zip(("fl", "fr", "bl", "br"), heights, strict=True))}
    f = tmp_path / "robot.json"
    f.write_text(_resigned(doc))
    return f


def test_a_re_signed_stance_the_robot_disagrees_with_is_discarded_and_the_demo_does_not_fall(lib, tmp_path, capsys):
    """Issue 24, break 5, reproduced: the file re-signed with a stance of one leg 25 mm long (the other
    three 8.3 mm short, so the four sum to zero and it is a stance levelling could have made). Before,
    levelling was skipped and the demo ended in `fault (fall)` (339 clamps). Now the first reading at it
    reads 12 mm off level, the stance is discarded with a notice and an event, levelling runs afresh and
    the demo walks to the end."""
    f = _stance_file(lib, tmp_path, [25.0, -8.3333, -8.3333, -8.3334])
    rc = main(["run", "--adapt", "--adaptation", str(f), "--script", str(DEMO), "--quiet", "--json"])
    out = capsys.readouterr()
    report = json.loads(out.out)
    assert rc == 0 and report["falls"] == 0 and report["final_state"] == "standing", out.err
    notices = [line for line in out.err.splitlines() if "discarded" in line]
    assert len(notices) == 1 and re.fullmatch(
        r"dyret: the adaptation file's stance \(fl \+25\.0, fr -8\.3, bl -8\.3, br -8\.3 mm\) discarded: the robot "
        r"stands 1\d\.\d mm off level at it \(tolerance 2 mm\); levelling afresh", notices[0]), out.err
    assert report["events"]["stance_discarded"] == 1
    st = report["stance"]
    assert st["discarded"]["leg_height_mm"] == [25.0, -8.333, -8.333, -8.333]
    assert max(abs(h) for h in st["leg_height_mm"].values()) < 2.0  # levelled afresh: the nominal robot
    saved = json.loads(f.read_text())["stance"]["leg_height_mm"]
    assert saved == pytest.approx(st["leg_height_mm"], abs=1e-3)  # the file now holds what the robot measured


def test_a_stance_levelling_cannot_produce_is_refused_before_the_robot_moves(lib, tmp_path, capsys):
    """The variant of the attack that fell even more surely (one leg 25 mm long, three 25 mm short) moves
    all four legs together, which levelling never does: refused at load, the file left as it was."""
    f = _stance_file(lib, tmp_path, [25.0, -25.0, -25.0, -25.0])
    text = f.read_text()
    err = _one_line_refusal(capsys, _run_args(f))
    assert "stance.leg_height_mm: not a stance levelling produces: expected the four heights summing to zero" in err
    assert f.read_text() == text


def test_a_loaded_stance_confirmed_by_the_robot_is_kept_and_levelled_on(lib):
    """The other side of the tolerance: a stance 1 mm in roll off the nominal robot's is this robot's (the
    reading is within VERIFY_MM), so levelling goes on from it instead of discarding it."""
    from dyretkit.lab.scenario import loopback_bus
    from dyretkit.runtime import RuntimeConfig
    from dyretkit.runtime.runtime import Runtime
    from dyretkit.runtime.state import State

    a = _fresh(lib)
    a.stance_mm = np.array([1.0, -1.0, 1.0, -1.0])
    rt = Runtime(lib, loopback_bus(), RuntimeConfig(adapt=True), adaptation=a)
    with rt:
        while rt.sm.state != State.WALKING and rt.t_ns < 10e9:
            rt.command(0.05, 0.0)
            rt.step()
    lv = rt.leveller
    assert lv.discarded is None and lv.verifying is False and lv.known
    assert lv.readings >= 2  # confirmed, then a step back towards level from it
    assert np.max(np.abs(lv.heights)) < 0.6


def test_a_stance_on_a_robot_that_cannot_be_read_is_dropped_not_walked_on(lib):
    """No IMU (the real robot over CAN today): nothing can confirm the file's stance, so it walks as it
    stands, on the model's own stance, and says so."""
    from dyretkit.runtime.stance import Leveller

    lv = Leveller(heights_mm=np.array([2.0, -2.0, 2.0, -2.0]))
    assert lv.pending and lv.verifying
    assert lv.give_up("no IMU") is True  # the legs move back: the runtime fades
    assert not lv.pending and lv.known and np.all(lv.heights == 0.0)
    assert lv.discarded["why"] == "it cannot be verified (no IMU)"
    assert lv.discarded["leg_height_mm"] == [2.0, -2.0, 2.0, -2.0]


def _tilted(roll_rad: float) -> np.ndarray:
    return np.array([np.cos(roll_rad / 2), np.sin(roll_rad / 2), 0.0, 0.0])  # w x y z, about x


def test_a_discarded_stance_levels_afresh_with_a_full_set_of_readings():
    """The first reading at a loaded stance reads 5 degrees of roll (16 mm of the roll mode): discarded,
    the legs back to zero, and levelling gets MAX_READINGS readings of its own before the robot walks as
    it stands, as a run without a file would."""
    from dyretkit.runtime.stance import MAX_READINGS, Leveller

    lv = Leveller(heights_mm=np.array([3.0, -3.0, 3.0, -3.0]))
    rest, dt = lv.kin.meta.rest_pose, 10_000_000
    t = 0
    moved = False
    while lv.readings == 0:
        moved = lv.still(t, rest, np.zeros(12), _tilted(np.radians(5.123456)))
        t += dt
    assert moved and not lv.verifying and np.all(lv.heights == 0.0) and lv.pending
    assert lv.discarded["leg_height_mm"] == [3.0, -3.0, 3.0, -3.0]
    assert lv.discarded["why"].startswith("the robot stands 1") and lv.discarded["why"].endswith(
        " mm off level at it (tolerance 2 mm)")
    assert lv.discarded["reading"] == [round(float(x), 4) for x in lv.last_reading]  # what it read, to 4 places
    assert lv.discarded["reading"][0] == 5.1235  # to 4 places
    assert lv.verifying is False
    pending = []
    while not lv.known:
        lv.still(t, rest, np.full(12, np.nan), _tilted(0.0))
        pending.append(lv.pending)
        t += dt
    assert lv.readings == 1 + MAX_READINGS and lv.skipped == MAX_READINGS  # a full set after the discard
    assert not lv.pending and pending.count(False) == 1  # waited until the last of them
    assert lv.discarded["leg_height_mm"] == [3.0, -3.0, 3.0, -3.0]  # still the first discard's record


def test_a_zero_stance_that_cannot_be_verified_moves_nothing():
    from dyretkit.runtime.stance import Leveller

    lv = Leveller(heights_mm=np.zeros(4))
    assert lv.give_up("no IMU") is False and lv.discarded is not None  # dropped, but no leg moved
    fresh = Leveller()  # no file: nothing to drop, nothing moves
    assert fresh.give_up("no IMU") is False and fresh.discarded is None and fresh.known


def test_a_stance_no_reading_could_confirm_is_dropped_when_the_readings_run_out():
    from dyretkit.runtime.stance import MAX_READINGS, Leveller

    lv = Leveller(heights_mm=np.array([2.0, -2.0, 2.0, -2.0]))
    q = np.array([1.0, 0.0, 0.0, 0.0])
    moved = [lv.still(k * 10_000_000, lv.kin.meta.rest_pose, np.full(12, np.nan), q)
             for k in range(int(MAX_READINGS * 1.25 * 100) + 10)]
    assert lv.skipped == MAX_READINGS and lv.known and not lv.pending
    assert sum(moved) == 1 and np.all(lv.heights == 0.0)  # one fade back, on the last reading
    assert lv.discarded["why"] == "no reading at it was finite"


def test_levelling_never_produces_a_stance_the_file_would_refuse():
    """One definition of the bound: what `bounded` leaves is what `reachable` accepts, for any step."""
    from dyretkit.runtime.stance import MAX_HEIGHT_MM, bounded, reachable

    rng = np.random.default_rng(0)
    modes = np.array([[1, -1, 1, -1], [1, 1, -1, -1], [1, -1, -1, 1]], dtype=float)
    for _ in range(200):
        h = bounded(rng.uniform(-40, 40, 3) @ modes)
        assert reachable(h) is None and np.max(np.abs(h)) <= MAX_HEIGHT_MM + 1e-12
    assert reachable(np.array([MAX_HEIGHT_MM, -MAX_HEIGHT_MM, 0.0, 0.0])) is None  # the edge is inside
    assert reachable(np.array([MAX_HEIGHT_MM + 1e-6, -MAX_HEIGHT_MM - 1e-6, 0.0, 0.0])) is not None
    assert reachable(np.array([0.0, 0.0, 0.0, 0.0009])) is None  # the file's rounding
    assert reachable(np.array([0.0, 0.0, 0.0, 0.001])) is None  # the tolerance itself is inside
    assert reachable(np.array([0.0, 0.0, 0.0, 0.0011])) is not None
    assert reachable(np.array([0.0, 0.0, 0.0, np.nan])) is not None
    h = bounded(np.array([50.0, -50.0, 10.0, -10.0]))
    np.testing.assert_allclose(h, [25.0, -25.0, 5.0, -5.0])  # scaled whole, not clipped leg by leg


# -- the file itself --------------------------------------------------------------------------------------
def test_a_file_without_its_checksum_is_refused(lib, tmp_path, capsys):
    doc = _fresh(lib).to_doc()
    doc.pop("sha256")
    f = tmp_path / "robot.json"
    f.write_text(json.dumps(doc))
    err = _one_line_refusal(capsys, _run_args(f))
    assert err == f'dyret: error: {f}: no "sha256": every adaptation file is saved with its checksum; refusing it'


@pytest.mark.parametrize("where, at", [
    ("top", ""), ("library", ": library"), ("observation", ": observations[0]"),
])
def test_an_unknown_key_is_refused_never_dropped(lib, tmp_path, capsys, where, at):
    """A key this reader does not know was read past and erased by the next save."""
    a = _fresh(lib)
    a.observe(1, np.array([0.5, 0.5]), a.labels[1] + 0.01)
    doc = a.to_doc()
    target = {"top": doc, "library": doc["library"], "observation": doc["observations"][0]}[where]
    target["calibration"] = 1
    f = tmp_path / "robot.json"
    f.write_text(_resigned(doc))
    err = _one_line_refusal(capsys, _run_args(f))
    assert f"{f}{at}: unknown key 'calibration' (this format has " in err, err
    assert err.endswith("refused rather than dropped")


def test_a_mean_residual_just_past_ten_boxes_is_refused_and_just_inside_is_read(lib, tmp_path, capsys):
    """`MAX_RESIDUAL` (10 boxes) by its effect: 10.5 boxes is a made-up file, 9.5 is read."""
    a = _fresh(lib)
    a.observe(1, np.array([0.5, 0.5]), a.labels[1] + 0.01)
    doc = a.to_doc()
    w = a.width
    for boxes, refused in ((10.5, True), (9.5, False)):
        mean = [boxes * float(w[0]), 0.0]
        doc["observations"][0] = {**doc["observations"][0], "n": 1, "mean": mean, "sumsq": [mean[0] ** 2, 0.0]}
        f = tmp_path / f"robot-{boxes}.json"
        f.write_text(_resigned(doc))
        b = _fresh(lib)
        if refused:
            with pytest.raises(UserError, match=r"observations\[0\]\.mean: more than 10 times the library's box"):
                b.load(f)
        else:
            b.load(f)
            assert b.gp.sum[1][0] == pytest.approx(boxes)


def test_a_sample_just_past_ten_boxes_from_its_label_is_a_glitch_and_one_inside_is_learned(lib):
    a = _fresh(lib)
    z = np.array([0.5, 0.5])
    a.observe(1, z, a.labels[1] + np.array([10.5, 0.0]))
    assert a.samples == 0 and a.gp.count[1] == 0
    a.observe(1, z, a.labels[1] + np.array([9.5, 0.0]))
    assert a.samples == 1 and a.gp.count[1] == 1


def test_a_far_gait_learned_to_do_the_command_exactly_is_still_not_chosen(lib):
    """The trust region by its effect: a gait labelled far from the command, learned to do exactly that
    command, is not picked on the GP's word (it was: on a blocked servo it picked a gait labelled 0.6 rad/s
    away and the robot fell). The choice stays among the gaits labelled within 1.5 of the library's cells."""
    a = _fresh(lib)
    dims = lib.grid_dims
    cell = max(1.0 / dims[0], 1.0 / dims[1])
    z = np.clip(a.labels[0] + np.array([0.5 * cell, 0.5 * cell]), 0.0, 1.0)
    d = np.hypot(*(a.labels - z).T)
    far = int(np.argmax(d))  # the gait labelled farthest from the command
    assert d[far] > 3 * 1.5 * cell
    for _ in range(8):
        a.observe(far, z, z)  # it does the command exactly, measured eight times
    a.drain()
    assert np.hypot(*(a.predicted()[far] - z)) < 0.01  # the GP believes it
    near = np.flatnonzero(d <= 1.5 * cell)
    assert len(near) >= 1 and np.min(np.hypot(*(a.predicted()[near] - z).T)) > 0.02  # the near ones miss more
    choice = a.choose(z, None, 0.05)
    assert choice.index != far and d[choice.index] <= 1.5 * cell


# -- robustness suites ------------------------------------------------------------------------------------
def test_a_suite_of_100_000_seeds_is_refused_in_one_line_before_anything_runs(tmp_path):
    """It was read, expanded into millions of runs in memory before the progress bar's first tick, and ran
    for days. A subprocess, so the old code fails by its timeout instead of running on."""
    suite = tmp_path / "many.yaml"
    suite.write_text("conditions:\n  - name: noise\n    seeds: [" + ", ".join(map(str, range(100_000)))
                     + "]\n    variation: {start_noise_rad: 1.0e-4}\n")
    done = subprocess.run([sys.executable, "-m", "dyretkit.cli", "library", "robustness", str(SHIPPED),
                           "--suite", str(suite), "--workers", "1"], capture_output=True, text=True, timeout=120,
                          cwd=ROOT)
    err = done.stderr.strip()
    assert done.returncode == 2 and len(err.splitlines()) == 1, done.stderr[-2000:]
    assert err.endswith("conditions[0].seeds: expected a list of 1 to 1000 item(s), got 100000"), err


# -- choose, against the rule its docstring states ----------------------------------------------------------
def _reference_choice(a: Adaptation, z: np.ndarray, current: int | None, reach: float):
    """The selection rule as adaptation.py's docstring states it, written out per gait: predicted
    b_i = label_i + mean_i; cost |clip(z) - b_i| - kappa |std_i| + fall_weight fall_rate_i + fall_penalty
    (if it fell here); only gaits labelled within the trust radius (else the 8 nearest); the current gait
    stays when it has fewer than `min_samples` cycles under this command, none missing by more than
    `leave_error`, when its last error is good enough, when it is within the hysteresis of the best, or (the
    conservative switch) when the gain in predicted miss does not beat the evidence's doubt; saturated when
    the command is outside the box or no candidate comes within `reach`."""
    import math

    c = a.cfg
    zc = [min(max(float(v), 0.0), 1.0) for v in z]
    pool = a.start_gp if a.starting else a.gp
    rows = []
    for i in range(len(a.ids)):
        mean, std = pool.mean[i], pool.std[i]
        if not a.starting and a.since_start and current == i:
            mean, std = a.start_gp.mean[i], a.start_gp.std[i]
        b = (a.labels[i][0] + mean[0], a.labels[i][1] + mean[1])
        err = math.hypot(b[0] - zc[0], b[1] - zc[1])
        cost = (err - c.kappa * math.hypot(std[0], std[1]) + c.fall_weight * a.fall_rate[i]
                + (c.fall_penalty if a.falls[i] > 0 else 0.0))
        rows.append((cost, err, b, math.hypot(a.labels[i][0] - zc[0], a.labels[i][1] - zc[1])))
    inside = [d <= a.trust_radius for *_, d in rows]
    if not any(inside):
        eighth = sorted(d for *_, d in rows)[min(7, len(rows) - 1)]
        inside = [d <= eighth for *_, d in rows]
    cands = [i for i in range(len(rows)) if inside[i]]
    best = min(cands, key=lambda i: (rows[i][0], i))
    if current is not None and current != best and inside[current]:
        settled = a.last_error.get(current)
        seen = a.command_errors.get(current, [])
        young = 0 < len(seen) < c.min_samples and max(seen) <= c.leave_error
        # the conservative switch: a gait measured under this command is left only when its predicted miss
        # exceeds the best's by the hysteresis plus switch_gate x (the best's std + the current gait's cycle
        # spread / sqrt(its pooled cycles, at most max_count)), unless a condition leads the labels by gate_margin
        ll = a.log_likelihood
        gated = c.switch_gate > 0 and not (len(ll) > 1 and max(ll[1:]) >= ll[0] + c.gate_margin)
        if gated and settled is not None:
            cycles = max(min(int(pool.count[current]), c.max_count), 1)
            std_best = math.hypot(*pool.std[best])
            doubt = std_best + float(pool.spread[current]) / math.sqrt(cycles)
            pays = rows[current][1] - rows[best][1] > c.hysteresis + c.switch_gate * doubt
        else:
            pays = True
        if (young or (settled is not None and settled <= c.good_enough)
                or rows[current][0] <= rows[best][0] + c.hysteresis or not pays):
            best = current
    outside = any(v < 0.0 or v > 1.0 for v in z)
    return best, rows[best][0], rows[best][2], outside or min(rows[i][1] for i in cands) > reach


@pytest.mark.parametrize("cfg, gaits", [({}, None), ({"separate_starts": True, "trust_cells": 0.5}, None),
                                        ({"min_samples": 2}, None), ({"switch_gate": 0.0}, None),
                                        ({"switch_gate": 2.0, "cycle_std": 0.1}, None),
                                        ({"trust_cells": 3.0}, None), ({"trust_cells": 0.0}, 5)])
def test_every_choice_is_the_stated_rule_through_a_run_of_changes(lib, cfg, gaits):
    """Random learning, falls, starts, commands (some outside the box, some on its edge), small nudges of
    the command with the chosen gait kept as the current one (as the runtime does), and after each change
    `choose` must give what the rule gives for that state: the cache never answers for an older state,
    and each term of the cost, the trust region (and its fallback to the 8 nearest, on a library of 5)
    and the hysteresis are what the docstring says."""
    from dataclasses import replace

    from dyretkit.runtime.adaptation import AdaptConfig

    rng = np.random.default_rng(7)
    library = lib if gaits is None else replace(lib, primitives=lib.primitives[:gaits])
    a = Adaptation.for_selector(Selector(library), AdaptConfig(**cfg))
    n = len(a.ids)
    z, current, reach, last = np.array([0.5, 0.5]), None, 0.05, None
    seen, kept = set(), 0
    for step in range(240):
        kind = ["observe", "fell", "command", "current", "start", "reach", "good", "nudge"][step % 8]
        if kind == "observe":
            i = int(rng.integers(n))
            a.observe(i, z, a.labels[i] + rng.normal(0.0, 0.05, 2))
        elif kind == "fell" and rng.random() < 0.3:
            a.fell(int(rng.integers(n)))
        elif kind == "command":
            r = rng.random()
            z = rng.uniform(-0.3, 1.3, 2) if r < 0.3 else rng.uniform(0.0, 1.0, 2)
            if r > 0.8:  # exactly on the box's edge: inside, not saturated by being outside
                z[int(rng.integers(2))] = float(rng.integers(2))
        elif kind == "current":
            r = rng.random()
            near = np.flatnonzero(np.hypot(*(a.labels - np.clip(z, 0, 1)).T) <= max(a.trust_radius, 0.2))
            current = (None if r < 0.2 else last if r < 0.6 or len(near) == 0 else int(rng.choice(near)))
        elif kind == "start":
            a.phase(bool(rng.random() < 0.5))
            if rng.random() < 0.5:
                a.since_start = bool(rng.random() < 0.5)
        elif kind == "reach":
            reach = float(rng.uniform(0.0, 0.3))
        elif kind == "good" and current is not None:
            # its last error: good enough, or nearly; or a miss of a cell or two (what the gate weighs)
            a.observe(current, z, z + rng.normal(0.0, 0.01 if rng.random() < 0.5 else 0.08, 2))
        elif kind == "nudge":
            z = np.clip(z + rng.normal(0.0, 0.02, 2), 0.0, 1.0)
            current = last
        got = a.choose(z, current, reach)
        want = _reference_choice(a, z, current, reach)
        assert (got.index, got.saturated) == (want[0], want[3]), (step, kind)
        assert got.cost == pytest.approx(want[1], abs=1e-12) and got.predicted == pytest.approx(want[2], abs=1e-12)
        seen.add(got.index)
        kept += current is not None and got.index == current
        again = a.choose(z, current, reach)  # asked twice: the same answer (from the cache)
        assert again is got
        last = got.index
    assert len(seen) >= min(5, n) and kept >= 20  # many different choices, and many a current gait kept


def test_a_truncated_file_is_named_once_with_the_json_reader_s_reason(lib, tmp_path, capsys):
    """The reader's own message is re-worded, not nested: the file's name once, then why."""
    text = json.dumps(_fresh(lib).to_doc())
    f = tmp_path / "robot.json"
    f.write_text(text[: len(text) // 2])
    err = _one_line_refusal(capsys, _run_args(f))
    assert err.startswith(f"dyret: error: {f}: not an adaptation file (bad or truncated JSON: "), err
    assert err.count(str(f)) == 1 and "None" not in err, err


def test_the_size_limit_and_the_words_for_a_file_that_is_not_one(lib, tmp_path, capsys):
    """A 2 MiB file (past the 1 MiB of a config, inside the 64 MiB of an adaptation file) is read and
    judged as JSON; a FIFO is refused as not an adaptation file, in those words."""
    big = tmp_path / "big.json"
    big.write_bytes(b" " * (2 * 1024 * 1024))
    err = _one_line_refusal(capsys, _run_args(big))
    assert "not an adaptation file (bad or truncated JSON" in err, err
    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    err = _one_line_refusal(capsys, _run_args(fifo))
    # refused as the output it also is, before it is read (decision 0032)
    assert err == (f"dyret: error: {fifo}: is a pipe (FIFO), not a file: the adaptation file is written to a "
                   "file and renamed into place, which a pipe, terminal or device cannot take; give a file name"), err


def test_a_good_enough_sample_is_heeded_before_the_worker_has_learned_it(lib):
    """In real time the update runs in a worker thread: a sample's error (which keeps a good-enough gait)
    is known at once, its posterior later. A choice cached before the sample must not answer after it."""
    import threading

    a = Adaptation.for_selector(Selector(lib), threaded=True)
    gate, entered = threading.Event(), threading.Event()

    def hold(_summary):
        entered.set()
        gate.wait(30)

    z = a.labels[1] + 0.01
    a.on_update = hold
    a.observe(0, z, a.labels[0] + 0.01)  # the worker learns it, then waits in `hold`
    try:
        assert entered.wait(30)
        a.on_update = None
        best = a.choose(z, None, 0.05).index
        near = [c for c in range(len(a.ids)) if np.hypot(*(a.labels[c] - z)) <= a.trust_radius]  # candidates
        stays = [c for c in near if c != best and a.choose(z, c, 0.05).index == best]
        assert stays, "no gait the choice would leave: the test proves nothing"
        c = stays[0]
        version = a.gp.version
        a.observe(c, z, z)  # it did the command exactly: good enough, keep it (learned later, in the worker)
        assert a.gp.version == version  # not learned yet
        assert a.choose(z, c, 0.05).index == c
    finally:
        gate.set()
        a.close()
