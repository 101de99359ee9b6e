"""Command timelines (YAML): what `dyret run --script` plays.

Either a list of entries, or a mapping {end: seconds, commands: [entries]}. An entry is
{t: seconds, speed: m/s, turn_rate: rad/s, label: text}; t is required and strictly increasing,
speed and turn_rate default to 0 (a stop). Without `end` the last entry lasts LAST_SEGMENT_S.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from dyretkit.errors import UserError
from dyretkit.schema import Custom, Field, Number, Record, Text, Where, load, setting
from dyretkit.userdata import read_yaml, shown

LAST_SEGMENT_S = 5.0
MAX_VALUE = 1e6  # |t|, |end| in s (11 days), |speed|, |turn_rate|: beyond it a run loops "forever"
_VALUE = Number(-MAX_VALUE, MAX_VALUE)


@dataclass(frozen=True)
class Step:
    """One command of a timeline, in force from `t` seconds until the next."""

    t: float = setting(check=Number(0.0, MAX_VALUE), help="seconds from the start")
    speed: float = setting(check=_VALUE, absent=0.0)
    turn_rate: float = setting(check=_VALUE, absent=0.0)
    label: str = setting(check=Text(), absent="")  # "#i" for the i-th entry when a file gives none


@dataclass(frozen=True)
class Script:
    """A command timeline: speed and turn-rate steps with their start times, and when the run ends."""

    steps: tuple[Step, ...]
    end: float
    source: str = ""

    def at(self, t: float) -> Step:
        """The entry in force at time t (the first one before it starts)."""
        cur = self.steps[0]
        for s in self.steps:
            if s.t <= t + 1e-9:
                cur = s
            else:
                break
        return cur


# The mapping form's top level; its commands are checked one by one (Step), to name the entry in errors.
TOP = Record({"end": Field(_VALUE, None), "commands": Field(Custom(lambda v, w: v, "a list of commands"),
                                                             help="a list of {t, speed, turn_rate}")},
             what="top-level key(s)")


def parse_script(doc, source: str = "<script>") -> Script:
    """Check a timeline already parsed from YAML (a list of {t, speed, turn_rate}, or a mapping with
    `commands` and `end`): times increasing, numbers finite, unknown keys refused."""
    end = None
    if isinstance(doc, dict):
        top = TOP(doc, Where(source))
        end, doc = top["end"], top["commands"]
    if not isinstance(doc, list) or not doc:
        raise UserError(f"{source}: expected a non-empty list of commands {{t, speed, turn_rate}}")
    steps: list[Step] = []
    for i, e in enumerate(doc):
        where = Where(f"{source}: entry {i}")
        if not isinstance(e, dict):
            where.fail(f"expected a mapping like {{t: 0, speed: 0.1, turn_rate: 0}}, got {shown(e)}")
        step = load(Step, {"label": f"#{i}", **e}, where)
        if steps and step.t <= steps[-1].t:
            where.fail(f"times must increase (t={step.t} after t={steps[-1].t})")
        steps.append(step)
    if end is None:
        end = steps[-1].t + LAST_SEGMENT_S
    if end <= steps[-1].t:
        raise UserError(f"{source}: 'end' ({end}) must be after the last entry (t={steps[-1].t})")
    return Script(tuple(steps), end, source)


def load_script(path: str | Path) -> Script:
    """Read and check a YAML timeline (safe YAML; any problem is one UserError line naming the file)."""
    return parse_script(read_yaml(path, "script"), str(path))


def constant_script(speed: float, turn_rate: float, duration: float) -> Script:
    """The timeline of `dyret run --speed/--turn-rate/--duration`: one command held for the whole run."""
    if not (math.isfinite(speed) and math.isfinite(turn_rate)):
        raise UserError("--speed and --turn-rate must be finite numbers")
    if not (0 < duration <= MAX_VALUE):
        raise UserError(f"--duration must be a positive number of seconds up to {MAX_VALUE:g}, got {duration}")
    return Script((Step(0.0, speed, turn_rate, "command"),), duration, "command line")
