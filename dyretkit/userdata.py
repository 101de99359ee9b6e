"""Reading what a user hands us: YAML through a safe, bounded loader and JSON through one strict reader,
mappings checked for unknown keys, and user text made safe to echo. One place, so every file a user gives
us fails the same way: one line naming the file (and line), quickly, whatever the file holds.

The bounds (docs/evolve.md, "Input limits"): a file is refused by size before it is read; a document
nested deeper than MAX_DEPTH, or one whose aliases expand to more than MAX_NODES nodes (an "alias
bomb" is a few hundred bytes that expand to billions), is refused while it is composed, before any
Python object is built from it.
"""

from __future__ import annotations

import json
import math
import re
import reprlib
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, NoReturn

import yaml

from dyretkit.errors import UserError

MAX_YAML_BYTES = 1024 * 1024  # configs and scripts are a few kB; 1 MiB is 20 000 script entries, seconds to parse
MAX_JSON_BYTES = 64 * 1024 * 1024  # run.json/state.json carry metric histories: MBs for long runs
MAX_DEPTH = 50  # our deepest document (a config's layouts.NAME.genes[i].joints) is 5 levels deep
MAX_NODES = 1_000_000  # nodes after alias expansion
ECHO_CHARS = 40  # how much of a user's value an error message repeats


class _TooBig(Exception):
    def __init__(self, what: str, mark: yaml.Mark | None = None):
        super().__init__(what)
        self.mark = mark


class _BoundedLoader(yaml.SafeLoader):
    """SafeLoader that refuses deep nesting while composing (before the recursive composer and
    constructor can exhaust the stack). Used where libyaml is missing."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: yaml.Node | None, index: int) -> yaml.Node | None:
        if self.check_event(yaml.AliasEvent):
            return super().compose_node(parent, index)
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise _TooBig(f"nested deeper than {MAX_DEPTH} levels", self.peek_event().start_mark)
        try:
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


_FastLoader = getattr(yaml, "CSafeLoader", None)


def _check_expansion(root: yaml.Node) -> None:
    """Size and depth of the document as Python will see it (each alias a full copy), from the node
    graph in time linear in its nodes: a subtree's size is computed once however often it is aliased."""
    done: dict[int, tuple[int, int]] = {}  # id(node) -> (expanded size, depth)
    busy: set[int] = set()
    total = 0

    def visit(node: yaml.Node, level: int) -> tuple[int, int]:
        nonlocal total
        key = id(node)
        if key in done:
            size, depth = done[key]
        elif key in busy:
            raise _TooBig("an alias refers to the node that contains it", node.start_mark)
        else:
            busy.add(key)
            size, depth = 1, 1
            if isinstance(node, yaml.MappingNode):
                _no_duplicate_keys(node)
            if isinstance(node, yaml.SequenceNode | yaml.MappingNode):
                children = (node.value if isinstance(node, yaml.SequenceNode)
                            else [c for kv in node.value for c in kv])
                for child in children:
                    s, d = visit(child, level + 1)
                    size += s
                    depth = max(depth, d + 1)
                    if size > MAX_NODES:
                        raise _TooBig(f"aliases expand to more than {MAX_NODES} nodes", child.start_mark)
            busy.discard(key)
            done[key] = (size, depth)
        if level + depth - 1 > MAX_DEPTH:
            raise _TooBig(f"nested deeper than {MAX_DEPTH} levels (an alias counts as a copy of what it names)", node.start_mark)
        total += size
        if total > MAX_NODES:
            raise _TooBig(f"aliases expand to more than {MAX_NODES} nodes", node.start_mark)
        return size, depth

    visit(root, 1)


def _no_duplicate_keys(node: yaml.MappingNode) -> None:
    """A key given twice in one mapping: YAML says it is an error, PyYAML keeps the last silently, and a
    user who set `friction` twice meant one of them. (A merge key `<<` may repeat what it merges.)"""
    seen: set[tuple[str, str]] = set()
    for k, _ in node.value:
        if isinstance(k, yaml.ScalarNode) and k.tag != "tag:yaml.org,2002:merge":
            if (k.tag, k.value) in seen:
                raise _TooBig(f"key {printable(k.value, ECHO_CHARS)!r} given twice", k.start_mark)
            seen.add((k.tag, k.value))


_SCAN_DEPTH = 1000  # flow brackets beyond this are refused before libyaml's recursive composer sees them
_BRACKETS = re.compile(r"[\[\]{}]")
_JSON_SCAN_DEPTH = 200  # JSON brackets beyond this are refused unparsed (MAX_DEPTH refuses beyond 50 after it)


def flow_depth_exceeded(text: str, limit: int = _SCAN_DEPTH) -> int | None:
    """Offset where `[`/`{` nesting passes `limit` (default _SCAN_DEPTH), or None. Brackets inside quotes count too: an
    overestimate only refuses a document no one writes. (Block nesting needs indentation: 1 MiB holds at
    most ~1450 levels, which the C composer recurses through safely.)"""
    depth = 0
    for m in _BRACKETS.finditer(text):
        if m.group() in "[{":
            depth += 1
            if depth > limit:
                return m.start()
        elif depth:
            depth -= 1
    return None


def refuse_deep_flow(text: str, where: str, limit: int = _SCAN_DEPTH) -> None:
    """Refuse (UserError, naming the line) a text whose `[`/`{` nesting passes `limit`, before a recursive
    parser sees it: libyaml's composer here, zenoh's JSON5 reader for a zenoh config (which overflows the
    stack and kills the process)."""
    deep = flow_depth_exceeded(text, limit)
    if deep is not None:
        raise UserError(f"{where}: refused at line {text.count(chr(10), 0, deep) + 1}: nested deeper than "
                        f"{MAX_DEPTH} levels")


def parse_yaml(text: str, where: str) -> Any:
    """A YAML document from text (safe types only, bounded as the module says). libyaml's composer when
    it is there (7x faster than PyYAML's), behind the bracket scan; the exact depth and expansion checks
    run on the node graph before any Python object is built."""
    refuse_deep_flow(text, where)
    loader = _FastLoader(text) if _FastLoader is not None else _BoundedLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_expansion(node)
        return loader.construct_document(node)
    except _TooBig as exc:
        at = f" at line {exc.mark.line + 1}" if exc.mark is not None else ""
        raise UserError(f"{where}: refused{at}: {exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or exc.__class__.__name__
        raise UserError(f"{where}: not valid YAML{at} ({printable(str(problem), 120)})") from None
    except RecursionError:  # a belt to the braces above
        raise UserError(f"{where}: nested too deeply") from None
    except ValueError as exc:  # the constructor's own refusals: an integer of more than 4300 digits
        raise UserError(f"{where}: not valid YAML ({printable(str(exc).splitlines()[0], 120)})") from None
    finally:
        loader.dispose()


def a_or_an(what: str) -> str:
    """`what` with its indefinite article, for messages that name a kind of file ("an adaptation file")."""
    return f"{'an' if what[:1].lower() in 'aeiou' else 'a'} {what}"


def regular_file(path: str | Path, what: str = "file") -> Path:
    """`path`, refused in one line unless it is a regular file (through symlinks): a directory, a FIFO or a
    device is not a file's contents, and opening a FIFO blocks until some writer comes."""
    p = Path(path)
    try:
        if p.is_file():
            return p
        exists = p.exists()
    except OSError as exc:  # a name too long, a permission on the way
        raise UserError(f"{p}: cannot read ({exc.strerror or exc.__class__.__name__})") from None
    if not exists and p.is_symlink():  # "not found" sent a user looking for a file that is right there
        raise UserError(f"{p}: a symlink that leads nowhere (dangling, or a loop), so not {a_or_an(what)}")
    raise UserError(f"{p}: not a regular file, so not {a_or_an(what)}" if exists else f"{p}: {what} not found")


def read_bytes(path: str | Path, what: str = "file", max_bytes: int = MAX_YAML_BYTES) -> bytes:
    """The bytes of a user's file, refused by size before reading (and never more than `max_bytes` + 1
    read, so a file that grows or a device that never ends cannot exhaust memory)."""
    p = regular_file(path, what)
    try:
        size = p.stat().st_size
        if size > max_bytes:
            raise UserError(f"{p}: {size} bytes, more than the {max_bytes} {a_or_an(what)} may have")
        with open(p, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise UserError(f"{p}: cannot read ({exc.strerror or exc.__class__.__name__})") from None
    if len(data) > max_bytes:
        raise UserError(f"{p}: more than the {max_bytes} bytes {a_or_an(what)} may have")
    return data


def _text(data: bytes, where: str) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise UserError(f"{where}: not a text file") from None


def read_yaml(path: str | Path, what: str = "file") -> Any:
    """The document in `path` (never executes anything; bounded in size, depth and alias expansion)."""
    p = Path(path)
    return parse_yaml(_text(read_bytes(p, what, MAX_YAML_BYTES), str(p)), str(p))


def _reject_constant(name: str) -> NoReturn:
    raise ValueError(f"{name} is not allowed")


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for k, v in pairs:
        if k in out:
            raise ValueError(f"duplicate key {printable(k, ECHO_CHARS)!r}")
        out[k] = v
    return out


def _json_depth_ok(doc: Any) -> bool:
    stack = [(doc, 1)]
    while stack:
        v, level = stack.pop()
        if isinstance(v, dict | list):
            if level > MAX_DEPTH:
                return False
            stack.extend((c, level + 1) for c in (v.values() if isinstance(v, dict) else v))
    return True


def parse_json(raw: bytes, where: str, strict: bool = False) -> Any:
    """JSON from bytes: UTF-8, at most MAX_DEPTH deep. `strict` (files a stranger may have made, like a
    library manifest): no NaN/Infinity literals and no duplicate keys either."""
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise UserError(f"{where}: not UTF-8 text") from None
    # refused before json's recursive scanner runs: at its recursion limit any finaliser the garbage
    # collector runs (a python-can bus's "not shut down" warning) fails in turn, far from here
    deep = flow_depth_exceeded(text, _JSON_SCAN_DEPTH)
    if deep is not None:
        raise UserError(f"{where}: nested too deeply (over {_JSON_SCAN_DEPTH} brackets open at line "
                        f"{text.count(chr(10), 0, deep) + 1})")
    try:
        if strict:
            doc = json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_no_duplicates)
        else:
            doc = json.loads(text)
    except RecursionError:
        raise UserError(f"{where}: nested too deeply") from None
    except ValueError as exc:  # json.JSONDecodeError is a ValueError; so are ours above
        raise UserError(f"{where}: not valid JSON ({printable(str(exc).splitlines()[0], 160)})") from None
    if not _json_depth_ok(doc):
        raise UserError(f"{where}: nested deeper than {MAX_DEPTH} levels")
    return doc


def read_json(path: str | Path, what: str = "file", max_bytes: int = MAX_JSON_BYTES, strict: bool = False) -> Any:
    """The JSON document in `path`, bounded like parse_json, refused by size before it is read."""
    p = Path(path)
    return parse_json(read_bytes(p, what, max_bytes), str(p), strict=strict)


def finite_float(v: Any) -> float | None:
    """`v` as a finite float, or None when it is not one. YAML and JSON hand us bools (which are ints
    in Python), integers beyond the double range (which `float()` and `math.isfinite` raise on), inf
    and nan; every numeric field a user writes goes through here so none of them can crash a check."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    try:
        x = float(v)
    except OverflowError:
        return None
    return x if math.isfinite(x) else None


def finite_range(v: Any) -> tuple[float, float] | None:
    """`v` as `(low, high)` when it is a two-item list of finite numbers with low < high, else None:
    gene ranges and descriptor ranges are both written this way, and each caller words its own error."""
    if not isinstance(v, list) or len(v) != 2:
        return None
    lo, hi = finite_float(v[0]), finite_float(v[1])
    if lo is None or hi is None or not lo < hi:
        return None
    return lo, hi


class _Repr(reprlib.Repr):
    def repr_int(self, x: int, level: int) -> str:  # repr() of a huge integer is slow, then refused
        return repr(x) if x.bit_length() <= 128 else f"<an integer of {x.bit_length()} bits>"


_REPR = _Repr()
_REPR.maxlevel, _REPR.maxdict, _REPR.maxlist, _REPR.maxtuple, _REPR.maxset = 2, 4, 4, 4, 4
_REPR.maxstring, _REPR.maxother, _REPR.maxlong = ECHO_CHARS, ECHO_CHARS, ECHO_CHARS


def shown(value: Any, limit: int = ECHO_CHARS) -> str:
    """A user's value as an error message may echo it: bounded work and length whatever the value is
    (str() of an alias-bombed list, or of a 10**100000 integer, would run for minutes)."""
    text = value if isinstance(value, str) else _REPR.repr(value)
    return printable(text, limit)


def printable(text: str, limit: int = 200) -> str:
    """`text` safe to print to a terminal: C0 and C1 control characters and DEL (which include the
    ANSI escape that starts colour and cursor sequences) as `\\xNN`, at most `limit` characters, with '…'
    when cut. Provenance, labels and names come from files anyone could have written."""
    out: list[str] = []
    n = 0
    for ch in str(text):
        o = ord(ch)
        piece = f"\\x{o:02x}" if (o < 0x20 or 0x7F <= o <= 0x9F) else ch
        if n + len(piece) > limit:
            return "".join(out) + "…"
        out.append(piece)
        n += len(piece)
    return "".join(out)


def reject_unknown_keys(mapping: dict, known: Iterable[str], where: str, what: str = "key(s)") -> None:
    """A misspelt key in a user's file must not be silently ignored (a default would run instead): one
    UserError line naming the unknown keys and the known ones."""
    known = set(known)
    unknown = set(mapping) - known
    if unknown:
        names = sorted(map(str, unknown))
        listed = ", ".join(shown(n) for n in names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")
        raise UserError(f"{where}: unknown {what} {listed} (known: {', '.join(sorted(known))})")


def did_you_mean(word: str, known: Sequence[str]) -> str:
    """'; did you mean 'quick'?' when `word` is a likely misspelling of one of `known` (difflib's ratio, as
    git and argparse suggest), else ''. Shown through `shown`, so a hostile name cannot flood the line."""
    import difflib

    close = difflib.get_close_matches(str(word), [str(k) for k in known], n=1, cutoff=0.6)
    return f"; did you mean '{shown(close[0])}'?" if close else ""
