"""One way to declare what a user may write in a file, and to check it (docs/architecture.md, "Config schemas").

A config is a frozen dataclass whose user-written fields are declared with `setting(default, check)`; `load`
reads a mapping into it and `check_fields` re-checks an instance built in code. A section that is not a
dataclass of its own (an evolve config's `mutation:`) is a `Record` of `Field`s. Every refusal is one
`UserError` line naming the file and the key path, in one grammar:

    FILE: key.sub[2].leaf: expected a finite number in (0, 600], got 1e+300

Unknown keys are refused with the key named (`userdata.reject_unknown_keys`); values are echoed through
`userdata.shown`, so a hostile value cannot make the message long or slow. No third-party library: the
checks are a few hundred lines, cost nothing at `dyret --help`, and keep the messages the tests pin.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NoReturn, TypeVar

from dyretkit.errors import UserError
from dyretkit.userdata import finite_float, reject_unknown_keys, shown

T = TypeVar("T")
_META = "dyretkit.schema"


class Where:
    """A place in a user's document: the file (with any context, `sim/x.yaml: condition a`) and the key path
    under it. Keys follow the file after ': ', and each other after '.'. `names` are the vocabularies a
    `Choice` may refer to by name (the robot's joints and legs), carried down with the place."""

    __slots__ = ("text", "_in_path", "names")

    def __init__(self, text: str, in_path: bool = False, names: Mapping[str, Sequence[str]] | None = None):
        self.text = text
        self._in_path = in_path
        self.names: Mapping[str, Sequence[str]] = names or {}

    def key(self, k: object) -> Where:
        return Where(f"{self.text}{'.' if self._in_path else ': '}{k}", True, self.names)

    def item(self, i: int) -> Where:
        return Where(f"{self.text}[{i}]", True, self.names)

    def fail(self, message: str) -> NoReturn:
        raise UserError(f"{self.text}: {message}")

    def __str__(self) -> str:
        return self.text


def place(where: str | Where, names: Mapping[str, Sequence[str]] | None = None) -> Where:
    """`where` as a Where. A plain string from a caller already names a key path (`eval`, `FILE: variation`),
    so keys under it are joined with '.' as they always were."""
    if isinstance(where, Where):
        return where if names is None else Where(where.text, where._in_path, {**where.names, **names})
    return Where(where, True, names)


def _interval(lo: float, hi: float, open_lo: bool, open_hi: bool) -> str:
    return f"{'(' if open_lo or math.isinf(lo) else '['}{lo:g}, {hi:g}{')' if open_hi or math.isinf(hi) else ']'}"


class Check:
    """One value's rule: called with the value and its place, returns the value as the program holds it (an
    int YAML wrote for a float field becomes a float) or fails with one line."""

    expect = "a value"

    def __call__(self, v: Any, where: Where) -> Any:
        raise NotImplementedError


@dataclass(frozen=True)
class Number(Check):
    """A finite number (or an integer) in an interval; bools are not numbers, whatever Python thinks."""

    lo: float = -math.inf
    hi: float = math.inf
    integer: bool = False
    open_lo: bool = False
    open_hi: bool = False

    @property
    def expect(self) -> str:  # type: ignore[override]
        kind = "an integer" if self.integer else "a finite number"
        return f"{kind} in {_interval(self.lo, self.hi, self.open_lo, self.open_hi)}"

    def __call__(self, v: Any, where: Where) -> float | int:
        if self.integer:
            x: float | int | None = v if isinstance(v, int) and not isinstance(v, bool) else None
        else:
            x = finite_float(v)
        if x is None or not ((self.lo < x) if self.open_lo else (self.lo <= x)) \
                or not ((x < self.hi) if self.open_hi else (x <= self.hi)):
            where.fail(f"expected {self.expect}, got {shown(v)}")
        return x


@dataclass(frozen=True)
class Flag(Check):
    expect = "true or false"

    def __call__(self, v: Any, where: Where) -> bool:
        if not isinstance(v, bool):
            where.fail(f"expected true or false, got {shown(v)}")
        return v


@dataclass(frozen=True)
class Text(Check):
    """A string; with `pattern`, one that matches it whole (`rule` says the pattern in words)."""

    pattern: re.Pattern[str] | None = None
    rule: str = ""
    nonempty: bool = False

    @property
    def expect(self) -> str:  # type: ignore[override]
        return self.rule or ("non-empty text" if self.nonempty else "text")

    def __call__(self, v: Any, where: Where) -> str:
        if not isinstance(v, str) or (self.nonempty and not v):
            where.fail(f"expected {self.expect}, got {shown(v)}")
        if self.pattern is not None and not self.pattern.match(v):
            where.fail(f"'{shown(v)}' must be {self.rule}")
        return v


@dataclass(frozen=True)
class Choice(Check):
    """One of `options`; a string names a vocabulary of the place (`Where.names`), known only at load time."""

    options: Sequence[str] | str
    what: str = "value"

    @property
    def expect(self) -> str:  # type: ignore[override]
        return f"a {self.what} name"

    def known(self, where: Where) -> Sequence[str]:
        return where.names.get(self.options, ()) if isinstance(self.options, str) else self.options

    def __call__(self, v: Any, where: Where) -> str:
        known = self.known(where)
        if not isinstance(v, str) or v not in known:
            where.fail(f"unknown {self.what} '{shown(v)}' (known: {', '.join(known)})")
        return v


@dataclass(frozen=True)
class Maybe(Check):
    """`check`, or null."""

    check: Check

    @property
    def expect(self) -> str:  # type: ignore[override]
        return f"{self.check.expect} or null"

    def __call__(self, v: Any, where: Where) -> Any:
        return None if v is None else self.check(v, where)


@dataclass(frozen=True)
class ListOf(Check):
    """A list of `item`s (a tuple in the program), its length bounded; `distinct`: no value twice."""

    item: Check
    min_len: int = 0
    max_len: int = 1_000_000
    distinct: bool = False

    @property
    def expect(self) -> str:  # type: ignore[override]
        return f"a list of {self.item.expect}"

    def __call__(self, v: Any, where: Where) -> tuple:
        if not isinstance(v, list | tuple):
            where.fail(f"expected {self.expect}, got {shown(v)}")
        if not self.min_len <= len(v) <= self.max_len:
            count = (f"{self.min_len}" if self.min_len == self.max_len else f"at least {self.min_len}"
                     if self.max_len >= 1_000_000 else f"{self.min_len} to {self.max_len}")
            where.fail(f"expected a list of {count} item(s), got {len(v)}")
        out = tuple(self.item(x, where.item(i)) for i, x in enumerate(v))
        if self.distinct:
            seen: set = set()
            for i, x in enumerate(out):
                if x in seen:
                    where.item(i).fail(f"{shown(x)} appears twice (the values must be distinct)")
                seen.add(x)
        return out


@dataclass(frozen=True)
class MapOf(Check):
    """A mapping name -> `value` (a joint's torque scale); with `keys`, only those names, sorted."""

    value: Check
    keys: Choice | None = None

    @property
    def expect(self) -> str:  # type: ignore[override]
        return f"a mapping of {self.keys.what if self.keys else 'name'} -> {self.value.expect}"

    def __call__(self, v: Any, where: Where) -> dict:
        doc = _mapping(v, where, self.expect)
        if self.keys is not None:
            reject_unknown_keys(doc, self.keys.known(where), str(where), f"{self.keys.what}(s)")
        return {str(k): self.value(x, where.key(k)) for k, x in sorted(doc.items(), key=lambda kv: str(kv[0]))}


@dataclass(frozen=True)
class Custom(Check):
    """A rule no other check states (a fraction written as "1/3"): `fn(value, where)`."""

    fn: Callable[[Any, Where], Any]
    expect: str = "a value"

    def __call__(self, v: Any, where: Where) -> Any:
        return self.fn(v, where)


class _Marker:
    def __init__(self, name: str):
        self.name = name

    def __repr__(self) -> str:
        return self.name


REQUIRED: Any = _Marker("REQUIRED")  # a key the file must give
OMIT: Any = _Marker("OMIT")  # a key the file leaves out is left out (a dataclass's own default fills in)


@dataclass(frozen=True)
class Field:
    """A key of a mapping: its check, its default (REQUIRED: none; OMIT: leave it out), and what it means
    (said when it is missing)."""

    check: Check
    default: Any = REQUIRED
    help: str = ""


@dataclass(frozen=True)
class Record(Check):
    """A mapping with known keys: unknown keys refused, each given key checked, missing ones defaulted."""

    fields: Mapping[str, Field] = field(default_factory=dict)
    what: str = "key(s)"

    expect = "a mapping"

    def __call__(self, v: Any, where: Where) -> dict[str, Any]:
        doc = _mapping({} if v is None else v, where, "a mapping")
        reject_unknown_keys(doc, self.fields, str(where), self.what)
        out: dict[str, Any] = {}
        for name, f in self.fields.items():
            if name in doc:
                out[name] = f.check(doc[name], where.key(name))
            elif f.default is REQUIRED:
                where.fail(f"missing '{name}'" + (f" ({f.help})" if f.help else ""))
            elif isinstance(f.check, Record):  # a section left out is an empty one: its own defaults
                out[name] = f.check(f.default, where.key(name))
            elif f.default is not OMIT:
                out[name] = f.default
        return out


def _mapping(v: Any, where: Where, expect: str) -> dict:
    if not isinstance(v, dict):
        where.fail(f"expected {expect}, got {type(v).__name__}")
    return v


# -- dataclasses -------------------------------------------------------------------------------------------
def setting(default: Any = REQUIRED, check: Check | None = None, *, factory: Callable[[], Any] | None = None,
            absent: Any = REQUIRED, help: str = "") -> Any:
    """A dataclass field a user may write, with its check (none: the field is not read from a file).
    `absent`: the value when a file leaves the key out, for a field the program must always pass."""
    meta = {_META: Field(check, absent, help)} if check is not None else {}
    if factory is not None:
        return field(default_factory=factory, metadata=meta)
    return field(default=dataclasses.MISSING if default is REQUIRED else default, metadata=meta)


def record_of(cls: type) -> Record:
    """The Record of a dataclass's `setting` fields (the keys a user may write, in declaration order)."""
    cached = cls.__dict__.get("_schema_record")
    if cached is not None:
        return cached
    fields = {}
    for f in dataclasses.fields(cls):
        spec = f.metadata.get(_META)
        if spec is not None:
            has_default = f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
            fields[f.name] = Field(spec.check, OMIT if has_default else spec.default, spec.help)
    rec = Record(fields)
    setattr(cls, "_schema_record", rec)  # noqa: B010 (a frozen dataclass: set on the class, once)
    return rec


@dataclass(frozen=True)
class Nested(Check):
    """A section that is a dataclass of its own."""

    cls: type

    expect = "a mapping"

    def __call__(self, v: Any, where: Where) -> Any:
        return load(self.cls, v, where)


def load(cls: type[T], doc: Any, where: str | Where, names: Mapping[str, Sequence[str]] | None = None) -> T:
    """An instance of the dataclass `cls` from a user's mapping (None: every default), checked whole."""
    return cls(**record_of(cls)(doc, place(where, names)))


def check_fields(obj: Any, where: str | Where, names: Mapping[str, Sequence[str]] | None = None) -> None:
    """Every `setting` of an instance built in code (`RuntimeConfig(rate_hz=0)`), by the same checks."""
    w = place(where, names)
    for name, f in record_of(type(obj)).fields.items():
        f.check(getattr(obj, name), w.key(name))
