"""Count the public names of dyretkit that carry a docstring (issue 14 asks for the figure).

Three sets, read from the source with `ast` (a dataclass without a docstring gets a generated `__doc__`,
so asking the imported object would overcount):
- exports: every name in a dyretkit package's `__all__` (what a library user imports from a package),
  resolved to the module that defines it;
- module level: every function and class whose name has no leading underscore (or, in a module with an
  `__all__`, every name it lists), defined at the top of a module whose path has no component starting
  with an underscore; the command modules (`cli.py`, `bench.py`, `remote/serve.py`: what `dyret` runs,
  not what a library user calls) are counted apart;
- methods: the public methods and properties of those classes outside the command modules. A method
  without its own docstring that overrides a documented one of a base class counts as documented: that
  is the text `help()` shows for it.
An empty docstring counts as none.

    python tools/docstrings.py            # a summary
    python tools/docstrings.py --missing  # and the names without one
"""

from __future__ import annotations

import argparse
import ast
import importlib
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGE = REPO / "dyretkit"
COMMAND_FILES = {"cli.py", "bench.py"}
COMMAND_MODULES = {"dyretkit.remote.serve"}


def _module(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


Def = ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef


def _documented(node: Def) -> bool:
    return bool(ast.get_docstring(node))


def _dunder_all(tree: ast.Module) -> set[str] | None:
    """The module's literal `__all__`, if it has one."""
    for n in tree.body:
        if (isinstance(n, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__" for t in n.targets)
                and isinstance(n.value, ast.List | ast.Tuple)):
            return {e.value for e in n.value.elts if isinstance(e, ast.Constant) and isinstance(e.value, str)}
    return None


def _defs(tree: ast.Module) -> list[Def]:
    return [n for n in tree.body if isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef)]


def definitions(path: Path) -> dict[str, bool]:
    """Top-level functions and classes of one file -> has a docstring."""
    tree = ast.parse(path.read_text(), str(path))
    return {n.name: _documented(n) for n in _defs(tree)}


def _public_files() -> list[Path]:
    out = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        if not any(p.startswith("_") and p != "__init__.py" for p in rel.parts):
            out.append(path)
    return out


def is_command(path: Path) -> bool:
    return path.name in COMMAND_FILES or _module(path) in COMMAND_MODULES


def _public(tree: ast.Module) -> list[Def]:
    listed = _dunder_all(tree)
    return [n for n in _defs(tree) if (n.name in listed if listed is not None else not n.name.startswith("_"))]


def module_level(commands: bool) -> dict[str, bool]:
    out = {}
    for path in _public_files():
        if is_command(path) != commands:
            continue
        tree = ast.parse(path.read_text(), str(path))
        for n in _public(tree):
            out[f"{_module(path)}.{n.name}"] = _documented(n)
    return out


def _inherited_doc(cls: type, name: str) -> bool:
    return any(getattr(getattr(base, name, None), "__doc__", None) for base in cls.__mro__[1:]
               if name in vars(base))


def methods() -> dict[str, bool]:
    out = {}
    for path in _public_files():
        if is_command(path):
            continue
        tree = ast.parse(path.read_text(), str(path))
        mod = None
        for cls in (n for n in _public(tree) if isinstance(n, ast.ClassDef)):
            for n in cls.body:
                if not isinstance(n, ast.FunctionDef | ast.AsyncFunctionDef) or n.name.startswith("_"):
                    continue
                doc = _documented(n)
                if not doc:
                    mod = mod or importlib.import_module(_module(path))
                    obj = getattr(mod, cls.name, None)
                    doc = isinstance(obj, type) and _inherited_doc(obj, n.name)
                out[f"{_module(path)}.{cls.name}.{n.name}"] = doc
    return out


def exports() -> dict[str, bool]:
    out = {}
    for init in sorted(PACKAGE.rglob("__init__.py")):
        pkg = importlib.import_module(_module(init))
        for name in getattr(pkg, "__all__", []):
            obj = getattr(pkg, name)
            mod = getattr(obj, "__module__", None)
            if not mod or not mod.startswith("dyretkit"):
                continue  # a constant: nothing to document on it
            src = importlib.import_module(mod).__file__
            defs = definitions(Path(str(src)))
            if name in defs:
                out[f"{pkg.__name__}.{name}"] = defs[name]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--missing", action="store_true", help="list the public names without a docstring")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(REPO))
    sets = (("package exports", exports()),
            ("module-level functions and classes (library modules)", module_level(commands=False)),
            ("methods and properties of those classes", methods()),
            ("module-level functions and classes (command modules)", module_level(commands=True)))
    for label, names in sets:
        done = sum(names.values())
        print(f"{label}: {done} of {len(names)} have a docstring ({100 * done / max(1, len(names)):.0f} %)")
        if args.missing:
            for n in sorted(k for k, v in names.items() if not v):
                print(f"  {n}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
