"""The one command-line argument module (dyretkit.cliargs): number rules, the parser, python-can's bus flags."""

from __future__ import annotations

import argparse
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from dyretkit import cliargs
from dyretkit.cli import main
from dyretkit.errors import UserError

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("rule, good, bad", [
    (cliargs.positive_float, [("0.5", 0.5), ("100", 100.0)],
     [("0", "must be a positive number, got 0"), ("-1", "must be a positive number"),
      ("inf", "must be a positive number"), ("nan", "must be a positive number"), ("x", "expected a number, got 'x'")]),
    (cliargs.fraction, [("0", 0.0), ("1", 1.0), ("0.25", 0.25)],
     [("1.5", "must lie in [0, 1], got 1.5"), ("-0.1", "must lie in [0, 1]"), ("nan", "must lie in [0, 1]"),
      ("x", "expected a number, got 'x'")]),
    (cliargs.positive_int, [("1", 1), ("8", 8)],
     [("0", "must be >= 1, got 0"), ("1.5", "expected a whole number, got '1.5'")]),
    (cliargs.count, [("0", 0), ("3", 3)], [("-1", "must be >= 0, got -1"), ("two", "expected a whole number")]),
    (cliargs.seed, [("0", 0), (str(2**63 - 1), 2**63 - 1)],
     [("-1", "must be >= 0, got -1"), (str(2**63), f"must be <= {2**63 - 1}")]),
])
def test_every_number_rule(rule, good, bad):
    for text, value in good:
        assert rule(text) == value
    for text, message in bad:
        with pytest.raises(argparse.ArgumentTypeError) as exc:
            rule(text)
        assert message in str(exc.value)


def test_a_bad_argument_is_one_dyret_error_line_naming_the_command_and_flag(capsys):
    assert main(["evolve", "--seed", "-3"]) == 2
    assert capsys.readouterr().err == "dyret: error: evolve: argument --seed: must be >= 0, got -3\n"
    assert main(["can", "load", "--rate", "0"]) == 2
    assert capsys.readouterr().err == "dyret: error: can load: argument --rate: must be a positive number, got 0\n"


def test_a_plain_argparse_parser_gets_the_bus_flags_at_once():
    p = argparse.ArgumentParser()
    cliargs.add_bus_arguments(p)
    args = p.parse_args(["-c", "x", "--fd", "--bus-kwargs", "receive_own_messages=True"])
    assert cliargs.bus_options(args) == {"interface": "virtual", "channel": "x", "bitrate": 1_000_000, "fd": True,
                                         "receive_own_messages": True}


def test_bus_flags_are_python_cans_with_our_defaults_and_the_old_spelling():
    p = cliargs.Parser(prog="dyret run")
    cliargs.add_bus_arguments(p)
    assert cliargs.bus_options(p.parse_args([])) == cliargs.BUS_DEFAULTS
    old = p.parse_args(["--can-interface", "socketcan", "--channel", "can0", "--bitrate", "500000"])
    new = p.parse_args(["-i", "socketcan", "-c", "can0", "-b", "500000"])
    assert cliargs.bus_options(old) == cliargs.bus_options(new) == {"interface": "socketcan", "channel": "can0",
                                                                    "bitrate": 500_000}
    with pytest.raises(UserError, match="run: argument -i/--interface: invalid choice: 'nosuch'"):
        p.parse_args(["--interface", "nosuch"])
    assert "--can-interface" not in p.format_help()  # the old spelling works but is not advertised


def test_open_can_bus_refuses_in_one_line():
    p = cliargs.Parser(prog="dyret can emulator")
    cliargs.add_bus_arguments(p)
    bus = cliargs.open_can_bus(p.parse_args(["-c", f"t-{uuid.uuid4().hex}"]))
    try:
        assert bus.channel_info  # a virtual bus, opened by python-can's create_bus_from_namespace
    finally:
        bus.shutdown()
    with pytest.raises(UserError, match=r"^cannot open CAN interface 'nosuch' channel 'dyret0': "):
        cliargs.open_can_bus(p.parse_args(["--can-interface", "nosuch"]))


def test_dyret_help_does_not_import_python_can_but_run_help_lists_its_flags():
    probe = ("import contextlib, io, sys\nfrom dyretkit.cli import main\n"
             "with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit): main(['--help'])\n"
             "print('can' in sys.modules)\n"
             "out = io.StringIO()\n"
             "with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit): main(['run', '--help'])\n"
             "print('--bus-kwargs' in out.getvalue(), '--interface' in out.getvalue())\n")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, cwd=REPO,
                         check=True, env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"}).stdout.split()
    assert out == ["False", "True", "True"]


def test_a_huge_grid_is_refused_with_a_short_echo():
    """`--grid 1<5000 zeros>x5` echoed ~2000 characters (int() refused it and argparse printed it all)."""
    import argparse

    from dyretkit.cliargs import grid_dims

    for text in ("1" + "0" * 5000 + "x5", "10x" + "9" * 50, "ab" * 3000):
        with pytest.raises(argparse.ArgumentTypeError) as exc:
            grid_dims(text)
        assert len(str(exc.value)) < 120, str(exc.value)
    assert grid_dims("10x20") == (10, 20)
