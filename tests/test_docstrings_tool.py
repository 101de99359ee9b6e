"""tools/docstrings.py, the counter behind issue 14's docstring figure, counts what `help()` would show."""

from __future__ import annotations

import ast
from pathlib import Path

from script_support import load_script

REPO = Path(__file__).resolve().parents[1]
tool = load_script("tools/docstrings.py")


def test_an_empty_docstring_is_none(tmp_path):
    src = tmp_path / "m.py"
    src.write_text('def a():\n    ""\n\n\ndef b():\n    """Why."""\n\n\nclass C:\n    x = 1\n')
    assert tool.definitions(src) == {"a": False, "b": True, "C": False}


def test_a_module_all_decides_what_is_public():
    tree = ast.parse('__all__ = ["_kept"]\n\ndef _kept():\n    pass\n\ndef dropped():\n    pass\n')
    assert [n.name for n in tool._public(tree)] == ["_kept"]
    tree = ast.parse("def _private():\n    pass\n\ndef public():\n    pass\n")
    assert [n.name for n in tool._public(tree)] == ["public"]


def test_an_override_of_a_documented_method_counts_as_documented():
    class Base:
        def run(self) -> None:
            """Why it runs."""

    class Child(Base):
        def run(self) -> None:
            pass

        def extra(self) -> None:
            pass

    assert tool._inherited_doc(Child, "run") and not tool._inherited_doc(Child, "extra")


def test_command_modules_are_counted_apart():
    pkg = REPO / "dyretkit"
    assert tool.is_command(pkg / "cli.py") and tool.is_command(pkg / "library" / "cli.py")
    assert tool.is_command(pkg / "remote" / "serve.py") and tool.is_command(pkg / "bench.py")
    assert not tool.is_command(pkg / "library" / "loader.py")
