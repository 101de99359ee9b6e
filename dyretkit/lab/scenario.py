"""Scenarios: the loopback robot built with a physics change the library was not evolved on, as data.

A scenario is a YAML file under `sim/scenarios/` (or anywhere, given by path): a name, a description and a
`variation:` mapping read by `dyretkit.robot.variation.Variation.from_dict` (the one definition of a
physics change). `dyret run --scenario NAME|FILE` walks the loopback robot (or the CAN emulator's robot)
built with it, so a user can watch the runtime adapt without a robot. Latency, which is not a model
array, is a setpoint delay of whole control periods in the simulated robot; start-pose noise is drawn
with the scenario's seed when the robot is reset.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from dyretkit.errors import UserError
from dyretkit.resources import resource_dir
from dyretkit.robot.physics import SimRobot
from dyretkit.robot.variation import Variation, perturb_state, vary_model
from dyretkit.schema import Custom, Text, Where, load, record_of, setting
from dyretkit.userdata import did_you_mean, read_yaml


def scenarios_dir() -> Path:
    """Where the shipped scenarios live (`--scenario NAME` looks here), inside the package's data."""
    return resource_dir("sim") / "scenarios"


@dataclass(frozen=True)
class Scenario:
    """A named physics change of the simulated robot, as a scenario file declares it."""

    name: str = setting(check=Text(nonempty=True))  # a file's own stem when it does not say
    description: str = setting(check=Text(), absent="")
    variation: Variation = setting(check=Custom(Variation.from_dict, "a mapping of Variation fields"),
                                   help="what differs from the nominal robot")
    source: str = ""  # the file it was read from (not written in it)

    @property
    def is_nominal(self) -> bool:
        """True when the scenario changes nothing: its loopback robot is the exact model the labels came from."""
        return self.variation.is_nominal


NOMINAL = Scenario("nominal", "the model the library was evolved on", Variation(), "")


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped under sim/scenarios/, sorted."""
    d = scenarios_dir()
    return sorted(p.stem for p in d.glob("*.yaml")) if d.is_dir() else []


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A shipped scenario by name (`low-friction`) or a YAML file by path; one-line errors."""
    text = str(name_or_path)
    if text == NOMINAL.name:
        return NOMINAL
    path = Path(text)
    if not (text.endswith((".yaml", ".yml")) or path.is_file()):
        path = scenarios_dir() / f"{text}.yaml"
        if not path.is_file():
            names = ["nominal", *shipped_scenarios()]
            raise UserError(f"--scenario {text}: no such scenario{did_you_mean(text, names)} "
                            f"(shipped: {', '.join(names)}; or give a YAML file)")
    doc = read_yaml(path, "scenario file")
    if not isinstance(doc, dict):
        raise UserError(f"{path}: a scenario is a mapping with {', '.join(record_of(Scenario).fields)}")
    return replace(load(Scenario, {"name": path.stem, **doc}, Where(str(path))), source=str(path))


class ScenarioRobot(SimRobot):
    """The simulated robot under a scenario: the varied model, seeded start noise, delayed setpoints.

    The latency is whole control periods: each `set_targets` (one per bus send, i.e. per control tick)
    queues the target and applies the one sent `latency_s` earlier; until then the first target holds."""

    def __init__(self, scenario: Scenario, femur_mm: float = 0.0, tibia_mm: float = 0.0,
                 control_period_s: float = 0.01):
        from dyretkit.robot.build import build_model

        self.scenario = scenario
        self._delay = int(round(scenario.variation.latency_s / control_period_s))
        self._queue: deque[np.ndarray] = deque()
        super().__init__(model=vary_model(build_model(femur_mm, tibia_mm), scenario.variation))

    def reset(self) -> None:
        import mujoco

        super().reset()
        v = self.scenario.variation
        if v.start_noise_rad > 0.0:
            spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
            state = np.empty(mujoco.mj_stateSize(self.model, spec))
            mujoco.mj_getState(self.model, self.data, state, spec)
            state = perturb_state(self.model, state, v.start_noise_rad, np.random.default_rng(v.seed), spec)
            mujoco.mj_setState(self.model, self.data, state, spec)
            mujoco.mj_forward(self.model, self.data)
        self._queue = deque()

    def set_targets(self, position: np.ndarray) -> None:
        if self._delay == 0:
            super().set_targets(position)
            return
        self._queue.append(np.array(position, dtype=np.float64))
        if len(self._queue) > self._delay:
            super().set_targets(self._queue.popleft())
        elif len(self._queue) == 1:
            super().set_targets(self._queue[0])


def scenario_robot(scenario: Scenario | None, femur_mm: float = 0.0, tibia_mm: float = 0.0,
                   control_period_s: float = 0.01) -> SimRobot:
    """The robot a loopback bus or the CAN emulator stands behind: nominal unless `scenario` changes it."""
    if scenario is None or scenario.is_nominal:
        return SimRobot(femur_mm=femur_mm, tibia_mm=tibia_mm)
    return ScenarioRobot(scenario, femur_mm, tibia_mm, control_period_s)


def loopback_bus(scenario: Scenario | None = None, femur_mm: float = 0.0, tibia_mm: float = 0.0,
                 control_period_s: float = 0.01, **kw):
    """A LoopbackBus on the scenario's robot (lockstep unless told otherwise)."""
    from dyretkit.bus.loopback import LoopbackBus

    robot = scenario_robot(scenario, femur_mm, tibia_mm, control_period_s)
    return LoopbackBus(control_period_s=control_period_s, femur_mm=femur_mm, tibia_mm=tibia_mm, robot=robot,
                       **kw)
