"""Golden frames: the committed bytes against the Python codec, an independent bit extraction, and the C
codec generated from the same DBC (compiled with gcc and run here)."""

from __future__ import annotations

import re
import shutil
import subprocess

import can
import cantools
import pytest

from dyretkit.can.codec import MALFORMED, Codec
from dyretkit.can.dbc import firmware_dir, protocol_frames
from dyretkit.can.generate import c_sources, generated_dir
from dyretkit.can.golden import golden_lines, golden_path, read_golden

GOLDEN = read_golden()


@pytest.fixture(scope="module")
def codec() -> Codec:
    return Codec()


def _msg(g):
    return can.Message(arbitration_id=g.frame_id, data=g.data, is_extended_id=False, is_fd=g.dlc > 8)


def test_golden_file_covers_every_message_and_the_rejections():
    def family(name: str) -> str:  # SETPOINT_1 and SETPOINT_2 share one layout
        return re.sub(r"_\d$", "", name)

    assert {family(g.name) for g in GOLDEN if g.kind == "frame"} == {family(f.name) for f in protocol_frames()}
    assert sum(g.kind == "reject" for g in GOLDEN) >= 5 and any(g.kind == "short" for g in GOLDEN)


@pytest.mark.parametrize("g", [g for g in GOLDEN if g.kind == "frame"], ids=lambda g: g.name)
def test_python_encodes_the_golden_bytes_and_decodes_the_values(codec, g):
    msg = codec.encode(g.name, g.values)
    assert msg.arbitration_id == g.frame_id
    assert bytes(msg.data) == g.data
    d = codec.decode(_msg(g))
    assert d is not None and d.name == g.name
    for k, v in g.values.items():
        scale = codec.message(g.name).get_signal_by_name(k).scale
        assert abs(d.values[k] - v) <= scale / 2, k


@pytest.mark.parametrize("g", [g for g in GOLDEN if g.kind != "frame"], ids=lambda g: f"{g.kind}-{g.name}")
def test_python_refuses_the_golden_rejects(codec, g):
    d, reason = codec.classify(_msg(g))
    assert d is None and reason == MALFORMED


def test_setpoint_bytes_by_hand():
    """Independent of cantools: 14-bit two's complement fields at bits 0, 14, 28, 42, sp_seq at 56."""
    for g in GOLDEN:
        if g.kind != "frame" or not re.fullmatch(r"SETPOINT_\d", g.name):
            continue
        word = int.from_bytes(g.data, "little")
        sids = sorted(k for k in g.values if k.endswith("_position"))
        for k, key in enumerate(sids):
            raw = (word >> (14 * k)) & 0x3FFF
            raw = raw - 0x4000 if raw & 0x2000 else raw
            assert raw * 0.0002 == pytest.approx(g.values[key], abs=1e-12)
        assert word >> 56 == g.values["sp_seq"]
    first = next(g for g in GOLDEN if g.name == "SETPOINT_0" and g.values.get("sp_seq") == 255)
    # 1.57 rad = raw 7850 = 0x1EAA: the low byte of the frame is 0xAA
    assert first.data[0] == 0xAA and first.data[7] == 0xFF


def test_golden_file_is_what_the_packer_wrote():
    """The generator (independent bit packer) reproduces the committed reference exactly."""
    assert [(g.kind, g.name, g.data) for g in golden_lines()] == [(g.kind, g.name, g.data) for g in GOLDEN]


@pytest.fixture(scope="module")
def c_exe(tmp_path_factory):
    """The C golden test, compiled once with gcc from the committed generated codec."""
    tmp_path = tmp_path_factory.mktemp("c")
    gcc = shutil.which("gcc")
    if gcc is None:  # a declared requirement (README, Quickstart): without it the C codec goes untested
        pytest.fail("gcc not found: the C codec test needs it (README: Quickstart; .ci/run installs it)")
    exe = tmp_path / "test_golden"
    gen = generated_dir()
    cmd = [gcc, "-std=c99", "-O1", "-Wall", "-Wextra", "-Werror", f"-I{gen}",
           str(firmware_dir() / "test" / "test_golden.c"), str(gen / "dyret.c"), "-lm", "-o", str(exe)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    return exe


def test_c_codec_passes_the_golden_frames(c_exe):
    exe = c_exe
    res = subprocess.run([str(exe), str(golden_path())], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr
    n = sum(1 for g in GOLDEN)
    assert f"{n} golden lines checked, 0 failures" in res.stdout


def test_c_test_fails_on_a_corrupted_golden_frame(c_exe, tmp_path):
    exe = c_exe
    text = golden_path().read_text()
    # flip one bit in the first setpoint frame's data
    line = next(x for x in text.splitlines() if x.startswith("frame SETPOINT_0"))
    parts = line.split()
    parts[4] = f"{int(parts[4][:2], 16) ^ 0x01:02x}" + parts[4][2:]
    bad = tmp_path / "bad.txt"
    bad.write_text(text.replace(line, " ".join(parts)))
    res = subprocess.run([str(exe), str(bad)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 1
    assert "packed bytes differ" in res.stderr and "decoded value differs" in res.stderr
    # and a reject line turned into an in-range frame is noticed too
    good_arm = next(x for x in text.splitlines() if x.startswith("frame ARM")).split()[4]
    rej = next(x for x in text.splitlines() if x.startswith("reject ARM"))
    bad.write_text(text.replace(rej, rej.replace(rej.split()[4], good_arm)))
    res = subprocess.run([str(exe), str(bad)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 1 and "out-of-range signal was accepted" in res.stderr


def test_committed_c_codec_is_what_this_cantools_generates():
    header = (generated_dir() / "dyret.h").read_text()
    made_by = re.search(r"generated by cantools version (\S+)\.", header).group(1)
    # pyproject.toml pins cantools to the version that generated the committed codec: a mismatch is an
    # environment that does not follow the pin (or a pin bumped without regenerating), never a skip
    assert made_by == cantools.__version__, (f"committed code is from cantools {made_by}, this is "
                                             f"{cantools.__version__}: install the pinned version")
    dbc = (firmware_dir() / "dyret.dbc").read_text()
    for name, text in c_sources(dbc).items():
        assert (generated_dir() / name).read_text() == text, name
