"""Scenarios as data (sim/scenarios/*.yaml): each loads, changes the robot it says it changes, and
`dyret run --scenario` walks that robot; bad names and files are one-line errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dyretkit.cli import main
from dyretkit.errors import UserError
from dyretkit.lab.scenario import (
    NOMINAL,
    ScenarioRobot,
    load_scenario,
    loopback_bus,
    scenario_robot,
    shipped_scenarios,
)
from dyretkit.robot.metadata import load_meta


def test_at_least_four_shipped_scenarios_each_a_real_change():
    names = shipped_scenarios()
    assert len(names) >= 4
    for n in names:
        sc = load_scenario(n)
        assert sc.name == n and sc.description and not sc.is_nominal
    assert load_scenario("nominal") is NOMINAL


def test_a_blocked_servo_stays_at_rest_whatever_it_is_told():
    meta = load_meta()
    bus = loopback_bus(load_scenario("blocked-servo"))
    bus.open()
    j = meta.joint_index("br_j0")
    from dyretkit.bus.base import JointCommand

    target = meta.rest_pose.copy()
    target[j] += 0.3
    for k in range(50):
        bus.send(JointCommand(k, target, k))
    assert abs(bus.receive().position[j] - meta.rest_pose[j]) < 0.02
    assert isinstance(bus.robot, ScenarioRobot)


def test_latency_delays_setpoints_by_whole_ticks(tmp_path):
    f = tmp_path / "late.yaml"
    f.write_text("name: late\ndescription: 30 ms late\nvariation: {latency_s: 0.03}\n")
    robot = scenario_robot(load_scenario(f), control_period_s=0.01)
    first = np.zeros(12)
    robot.set_targets(first)
    for k in range(1, 4):
        robot.set_targets(np.full(12, 0.01 * k))
        np.testing.assert_allclose(robot.data.ctrl, np.clip(first, robot._lo, robot._hi))  # still the first
    robot.set_targets(np.full(12, 0.04))
    np.testing.assert_allclose(robot.data.ctrl, np.clip(np.full(12, 0.01), robot._lo, robot._hi))


def test_start_noise_is_seeded(tmp_path):
    f = tmp_path / "noisy.yaml"
    f.write_text("name: noisy\ndescription: d\nvariation: {start_noise_rad: 0.05, seed: 3}\n")
    a, b = (scenario_robot(load_scenario(f)) for _ in range(2))
    nominal = scenario_robot(None)
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
    assert np.abs(a.data.qpos[7:19] - nominal.data.qpos[7:19]).max() > 1e-3


@pytest.mark.parametrize("text, message", [
    ("- 1\n- 2\n", "a scenario is a mapping"),
    ("name: x\ndescription: d\n", "bad.yaml: missing 'variation' \\(what differs"),
    ("name: x\nvariation: {friction: 9}\n", r"variation.friction: expected a finite number in \[0.05, 3\], got 9"),
    ("name: x\nvariation: {}\ncolour: red\n", "colour"),
    ("name: x\nvariation: {blocked: [knee]}\n", "unknown joint"),
    # a key given twice: PyYAML kept the last silently
    ("name: x\nvariation: {friction: 0.5}\nvariation: {friction: 1.0}\n", "line 3: key 'variation' given twice"),
    ("name: x\nvariation:\n  friction: 0.5\n  friction: 1.0\n", "key 'friction' given twice"),
    # an integer of 5000 digits: the YAML constructor's ValueError was a traceback
    ("name: x\nvariation: {payload_kg: " + "9" * 5000 + "}\n", "not valid YAML \\(Exceeds the limit"),
])
def test_bad_scenario_files_are_one_line_errors(tmp_path, text, message):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(UserError, match=message) as exc:
        load_scenario(f)
    assert "\n" not in str(exc.value)


def test_an_unknown_name_lists_the_shipped_ones():
    with pytest.raises(UserError, match="low-friction"):
        load_scenario("moon-gravity")


def test_dyret_run_on_a_scenario_walks_a_different_robot(capsys):
    """The same command on the slippery floor goes differently than on the nominal robot."""
    out = {}
    for sc in ("nominal", "low-friction"):
        assert main(["run", "--scenario", sc, "--speed", "0.05", "--turn-rate", "0.3", "--duration", "5",
                     "--quiet", "--json"]) == 0
        out[sc] = json.loads(capsys.readouterr().out)["segments"][0]
    assert out["nominal"]["achieved_turn_rate"] != pytest.approx(out["low-friction"]["achieved_turn_rate"], abs=1e-3)
    assert main(["run", "--scenario", "low-friction", "--bus", "can", "--speed", "0.05", "--quiet"]) == 2
    assert "needs --emulate" in capsys.readouterr().err
    assert main(["run", "--scenario", "nope", "--speed", "0.05", "--quiet"]) == 2
    assert "no such scenario" in capsys.readouterr().err


def test_a_merge_key_may_repeat_what_it_merges(tmp_path):
    """The duplicate-key refusal is for a key written twice, not for YAML's merge (`<<`) overriding."""
    f = tmp_path / "merged.yaml"
    f.write_text("base: &b {friction: 0.5, payload_kg: 0.2}\nname: merged\nvariation:\n  <<: *b\n  friction: 0.6\n")
    with pytest.raises(UserError, match="base"):  # an unknown top-level key, not a duplicate
        load_scenario(f)
    f.write_text("name: merged\nvariation: &v {friction: 0.6}\n")
    assert load_scenario(f).variation.friction == 0.6
    from dyretkit.userdata import parse_yaml

    doc = parse_yaml("a: &x {p: 1, q: 2}\nb:\n  <<: *x\n  p: 3\n", "m.yaml")
    assert doc["b"] == {"p": 3, "q": 2}
