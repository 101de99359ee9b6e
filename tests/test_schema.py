"""The one config mechanism (dyretkit.schema): each check refuses in one line naming the file and the key."""

from __future__ import annotations

import re
from dataclasses import dataclass

import pytest

from dyretkit.errors import UserError
from dyretkit.schema import (
    Choice,
    Field,
    Flag,
    ListOf,
    MapOf,
    Maybe,
    Nested,
    Number,
    Record,
    Text,
    Where,
    check_fields,
    load,
    setting,
)


@dataclass(frozen=True)
class Inner:
    gain: float = setting(1.0, Number(0.0, 2.0, open_lo=True))


@dataclass(frozen=True)
class Demo:
    name: str = setting(check=Text(re.compile(r"\A[a-z]+\Z"), "lower-case letters"))
    count: int = setting(3, Number(1, 10, integer=True))
    ratio: float = setting(0.5, Number(0.0, 1.0, open_hi=True))
    on: bool = setting(False, Flag())
    joints: tuple[str, ...] = setting((), ListOf(Choice("joints", "joint"), max_len=3, distinct=True))
    scales: dict = setting(check=Maybe(MapOf(Number(0.0, 1.0), Choice("joints", "joint"))), factory=dict)
    inner: Inner = setting(check=Nested(Inner), factory=Inner)
    note: str = ""  # not a setting: a file may not write it


NAMES = {"joints": ("a_j0", "a_j1")}


def _refused(doc, names=NAMES) -> str:
    with pytest.raises(UserError) as exc:
        load(Demo, doc, Where("f.yaml"), names)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith("f.yaml: ")
    return msg


def test_a_valid_document_loads_with_defaults_and_conversions():
    d = load(Demo, {"name": "x", "count": 2, "ratio": 0, "joints": ["a_j1"], "inner": {"gain": 2}},
             Where("f.yaml"), NAMES)
    assert d == Demo(name="x", count=2, ratio=0.0, joints=("a_j1",), inner=Inner(2.0))
    assert isinstance(d.ratio, float) and isinstance(d.count, int)


@pytest.mark.parametrize("doc, message", [
    ({"name": "x", "colour": 1}, "f.yaml: unknown key(s) colour (known: count, inner, joints, name, on, ratio, scales)"),
    ({"name": "x", "note": "n"}, "f.yaml: unknown key(s) note"),
    ({"count": 2}, "f.yaml: missing 'name'"),
    ({"name": "X1"}, "f.yaml: name: 'X1' must be lower-case letters"),
    ({"name": 5}, "f.yaml: name: expected lower-case letters, got 5"),
    ({"name": "x", "count": 2.5}, "f.yaml: count: expected an integer in [1, 10], got 2.5"),
    ({"name": "x", "count": True}, "f.yaml: count: expected an integer in [1, 10], got True"),
    ({"name": "x", "count": 11}, "f.yaml: count: expected an integer in [1, 10], got 11"),
    ({"name": "x", "ratio": 1.0}, "f.yaml: ratio: expected a finite number in [0, 1), got 1.0"),
    ({"name": "x", "ratio": float("nan")}, "f.yaml: ratio: expected a finite number in [0, 1), got nan"),
    ({"name": "x", "ratio": 10 ** 400}, "f.yaml: ratio: expected a finite number in [0, 1), got <an integer"),
    ({"name": "x", "ratio": "half"}, "f.yaml: ratio: expected a finite number in [0, 1), got half"),
    ({"name": "x", "on": "yes please"}, "f.yaml: on: expected true or false, got yes please"),
    ({"name": "x", "joints": "a_j0"}, "f.yaml: joints: expected a list of a joint name, got a_j0"),
    ({"name": "x", "joints": ["a_j0"] * 4}, "f.yaml: joints: expected a list of 0 to 3 item(s), got 4"),
    ({"name": "x", "joints": ["a_j0", "a_j0"]}, "f.yaml: joints[1]: a_j0 appears twice"),
    ({"name": "x", "joints": ["knee"]}, "f.yaml: joints[0]: unknown joint 'knee' (known: a_j0, a_j1)"),
    ({"name": "x", "scales": {"zz": 1}}, "f.yaml: scales: unknown joint(s) zz"),
    ({"name": "x", "scales": {"a_j0": 2}}, "f.yaml: scales.a_j0: expected a finite number in [0, 1], got 2"),
    ({"name": "x", "inner": {"gain": 0}}, "f.yaml: inner.gain: expected a finite number in (0, 2], got 0"),
    ({"name": "x", "inner": {"gian": 1}}, "f.yaml: inner: unknown key(s) gian"),
    ({"name": "x", "inner": [1]}, "f.yaml: inner: expected a mapping, got list"),
    ([1, 2], "f.yaml: expected a mapping, got list"),
])
def test_each_check_refuses_in_one_line_naming_file_and_key(doc, message):
    assert message in _refused(doc)


def test_a_hostile_value_is_echoed_short():
    assert len(_refused({"name": "x", "ratio": [1] * 100_000})) < 200
    assert len(_refused({"name": "x" * 100_000 + "Y"})) < 200


def test_a_string_place_continues_a_key_path_and_instances_are_checked_alike():
    with pytest.raises(UserError, match=r"^run.yaml: eval.gain: expected a finite number in \(0, 2\], got -1$"):
        load(Inner, {"gain": -1}, "run.yaml: eval")
    with pytest.raises(UserError, match=r"^--.gain: expected a finite number in \(0, 2\], got 5$"):
        check_fields(Inner(gain=5), "--")
    check_fields(Inner(), "--")


def test_a_record_fills_defaults_and_a_missing_section_gets_its_own():
    rec = Record({"a": Field(Number(0, 1), 0.5), "sub": Field(Record({"b": Field(Flag(), True)}), None),
                  "c": Field(Text(), help="what c is")})
    assert rec({"c": "x"}, Where("f")) == {"a": 0.5, "sub": {"b": True}, "c": "x"}
    with pytest.raises(UserError, match=r"^f: missing 'c' \(what c is\)$"):
        rec({}, Where("f"))
