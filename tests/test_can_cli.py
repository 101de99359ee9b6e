"""`dyret can ...` (with `dyret can emulator`, and its old spelling `dyret emulator`), as the README shows them."""

from __future__ import annotations

import uuid

from dyretkit.bus.base import JointCommand
from dyretkit.bus.registry import can_bus
from dyretkit.cli import main
from dyretkit.robot import load_meta


def test_can_load_prints_the_table_and_refuses_an_over_budget_rate(capsys):
    assert main(["can", "load", "--rate", "100"]) == 0
    out = capsys.readouterr().out
    assert "| 0x100 | SETPOINT_0 | HOST | 8 | 100 | 135.0 | 1.35 |" in out
    assert "| 0x241 | IMU_GYRO | FIRMWARE | 8 | 100 | 135.0 | 1.35 |" in out  # the IMU at its own 100 Hz
    assert "**20.87**" in out  # 16.81 % before the IMU frames (4.05 %)
    assert main(["can", "load", "--rate", "500"]) == 2
    cap = capsys.readouterr()
    assert "**85.66**" in cap.out
    assert cap.err.startswith("dyret: error: CAN bus load 85.7 % exceeds the 70 % limit")
    assert main(["can", "load", "--rate", "480", "--fd"]) == 0  # FD: 495 Hz is the most within 70 %


def test_can_generate_check_reports_current_files(capsys):
    assert main(["can", "generate", "--check"]) == 0
    assert "all generated CAN files are current" in capsys.readouterr().out


def test_can_inspect_counts_a_log(tmp_path, capsys):
    log = tmp_path / "run.log"
    rest = load_meta().rest_pose
    with can_bus(interface="virtual", channel=f"t-{uuid.uuid4().hex}", emulate=True, log_path=log) as bus:
        bus.arm()
        for k in range(1, 6):
            bus.send(JointCommand(t_ns=k * 10_000_000, position=rest))
            bus.receive()
    assert main(["can", "inspect", str(log)]) == 0
    lines = dict(line.split() for line in capsys.readouterr().out.splitlines())
    assert lines["SETPOINT_0"] == "5" and lines["ARM"] == "1" and int(lines["TELEM_POS_0"]) == 6
    assert not any(k.startswith("<") for k in lines)  # nothing refused
    bad = tmp_path / "x.txt"
    bad.write_text("hello")
    assert main(["can", "inspect", str(bad)]) == 2
    assert "expected a .asc, .blf or .log" in capsys.readouterr().err


def test_emulator_command_runs_for_a_duration(capsys):
    ch = f"t-{uuid.uuid4().hex}"
    assert main(["can", "emulator", "--interface", "virtual", "--channel", ch, "--duration", "0.3"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("state DISARMED;")
    sent = int(out.split("frames_sent ")[1].split(",")[0].split()[0])
    assert sent >= 10  # it announced itself and kept sending telemetry
    assert main(["emulator", "--can-interface", "nosuch", "--duration", "0.1"]) == 2  # the old spellings
    assert "cannot open CAN interface 'nosuch'" in capsys.readouterr().err
