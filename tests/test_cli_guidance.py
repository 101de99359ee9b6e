"""A CLI that guides (issue 26): a misspelt name gets "did you mean" and the list of what exists, an interface
that will not open gets a next step, help lists what the code accepts, a run too short to walk is warned
about, a bus fault ends the run at once, and a long phase has a progress bar."""

from __future__ import annotations

import json
import re

import pytest

from dyretkit.cli import build_parser, main


def _error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("dyret: error:") and "\n" not in err, err
    return err


@pytest.mark.parametrize(("argv", "wanted", "listed"), [
    (["run", "--library", "dyret-defualt", "--speed", "0.1"], "did you mean 'dyret-default'?", "dyret-default"),
    (["library", "validate", "dyret-defualt"], "did you mean 'dyret-default'?", "dyret-default"),
    (["evolve", "--config", "quik"], "did you mean 'quick'?", "robust"),
    (["run", "--scenario", "weak-servo", "--speed", "0.1"], "did you mean 'weak-servos'?", "short-leg"),
    (["library", "robustness", "dyret-default", "--suite", "smok"], "did you mean 'smoke'?", "held-out"),
])
def test_a_misspelt_name_gets_did_you_mean_and_the_list(argv, wanted, listed, capsys):
    assert main(argv) == 2
    err = _error(capsys)
    assert wanted in err and listed in err


def test_a_name_far_from_any_gets_the_list_without_a_guess(capsys):
    assert main(["run", "--library", "zzzz", "--speed", "0.1"]) == 2
    err = _error(capsys)
    assert "did you mean" not in err and "libraries in primitives/: dyret-default" in err


def test_a_can_interface_that_will_not_open_names_the_next_step(capsys):
    """SocketCAN is absent (or can0 down, or no such channel) here: the error says what to try."""
    assert main(["run", "--bus", "can", "--interface", "socketcan", "--channel", "nosuchcan9", "--speed", "0",
                 "--duration", "2", "--quiet"]) == 2
    err = _error(capsys)
    assert "cannot open CAN interface 'socketcan'" in err and "--interface virtual --emulate" in err


def _help(*path: str) -> str:
    parser = build_parser()
    for name in path:
        parser = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction").choices[name]
    return " ".join(parser.format_help().split())  # one line: argparse wraps where it likes


def _listed_after(text: str, flag: str, until: str) -> set[str]:
    """The names a flag's help lists: the words between the flag and `until`."""
    part = text.split(flag, 2)[2] if text.count(flag) > 1 else text.split(flag, 1)[1]
    part = part.split(until, 1)[0]
    return {w for w in re.split(r"[\s,()]+", part) if re.fullmatch(r"[a-z][a-z0-9_-]*", w)} - {"default", "or", "a"}


def test_help_lists_the_choices_the_code_accepts():
    from dyretkit.evolve.config import CONFIG_NAMES
    from dyretkit.lab.compare import MODES
    from dyretkit.record.replay import ROLES

    assert _listed_after(_help("evolve"), "--config NAME|FILE", "YAML") == set(CONFIG_NAMES)
    assert "robust" in _help("evolve")
    roles = _help("replay").split("(repeatable):", 1)[1].split(" --", 1)[0]
    assert {w.strip(" ,.") for w in re.split(r",| or ", roles) if w.strip(" ,.")} == set(ROLES)
    modes = _help("bench", "adaptation").split("comma-separated of ", 1)[1].split(" ", 1)[0]
    assert set(modes.split(",")) == set(MODES)
    from dyretkit.bus.registry import BACKENDS

    for command in ("run", "serve"):
        assert f"--bus {{{','.join(BACKENDS)}}}" in _help(command)  # argparse's choices are the registry's


def test_serve_help_offers_no_flag_serve_refuses():
    assert "--emulate" not in _help("serve")  # serve lives on the wall clock; the emulator runs in lockstep
    assert "--emulate" in _help("run")
    assert "--log-dir" in _help("serve") and "--log-dir" in _help("run")


def test_a_run_shorter_than_arming_is_warned_about(capsys):
    assert main(["run", "--speed", "0.1", "--duration", "0.5", "--quiet"]) == 0
    out = capsys.readouterr()
    assert "dyret: warning: the run (0.5 s) ends before the arming ramp does (1 s)" in out.err
    assert "final state: arming" in out.out


def test_a_run_long_enough_to_walk_is_not_warned_about(capsys):
    assert main(["run", "--speed", "0.1", "--duration", "2", "--quiet"]) == 0
    assert "warning" not in capsys.readouterr().err


def test_a_bus_fault_ends_the_run_at_once_with_its_reason(capsys):
    """No firmware on the virtual bus: the telemetry timeout latches a fault after 100 ms, and the run ends
    there (it used to tick out the whole 30 s)."""
    assert main(["run", "--bus", "can", "--speed", "0.05", "--duration", "30", "--quiet", "--json"]) == 1
    out = capsys.readouterr()
    report = json.loads(out.out)
    assert report["final_state"] == "fault" and report["loop"]["ticks"] < 100  # of 3000
    assert "no telemetry from the firmware within 100 ms" in out.err


def test_the_robust_labels_of_the_initial_population_have_their_own_progress(tmp_path, capsys):
    """`dyret evolve --evals 0`: the screen's bar reaches 100 % first; the labels then show their own bar."""
    # 10 genomes: 8 pass the screen (seed 0), so there are labels to show a bar for; 30 made 26, at 3x the cost
    assert main(["evolve", "--evals", "0", "--init", "10", "--workers", "1", "--out", str(tmp_path / "r")]) == 0
    err = capsys.readouterr().err
    assert "robust labels" in err and re.search(r"robust labels: *100%", err)
