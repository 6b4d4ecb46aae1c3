"""Imports sit at module top (ARCHITECTURE.md); a project import inside a function says why, in one comment.

Every import of a GraspZoo module (``zoo``, ``zoo.*``, ``datamodules``, ``datamodules.*`` or a
relative one) inside a function body of ``zoo/`` or ``datamodules/`` carries a reason comment on its
own line(s) or on the comment line directly above it, in one of two forms::

    # local: light entry point   a module that ``zoo --help`` (the CLI registry imports every verb
                                 module) or a light verb path does not load: a verb's thread, data or
                                 interop module, or one that would bring Lightning, cv2 ... with it
    # local: optional NAME       the module needs the optional library NAME (zoo/_optional.py)

Text may follow the form (``# local: light entry point (zoo classify with GOOD features ...)``).
Never to dodge an import cycle: grimp's graph holds function-level imports too, and
tests/test_architecture.py allows no cycle in it. The reasons are checked: a light-entry-point
import names a module that ``zoo --help`` does not load (one it loads anyway goes to the top, for
free), an optional one an optional library. The number of local imports may only go down
(:data:`MAX_LOCAL`).
"""
from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

from zoo._optional import EXTRAS

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("zoo", "datamodules")
REASON = re.compile(r"#\s*local:\s*(?:(light entry point)|optional ([\w.-]+))\b")
#: libraries a ``# local: optional NAME`` may name: zoo/_optional.py's, the ``wandb`` extra, and numba
#: (a dependency, but zoo.tog.contact runs without it and its import is slow: zoo/tog/_kernels.py)
OPTIONAL = set(EXTRAS) | {"wandb", "numba"}
#: the local project imports there are now (82 before they said why); lower it when one goes to the
#: top, never raise it
MAX_LOCAL = 45
#: files whose local imports are not checked yet (a file being reworked elsewhere, entered with a
#: comment saying so; drop the entry once its file carries the reasons)
PENDING: set[str] = set()


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _absolute(node: ast.ImportFrom, module: str, is_package: bool) -> str:
    """The absolute module name of a ``from ... import`` (relative ones resolved against ``module``)."""
    if not node.level:
        return node.module or ""
    base = module.split(".")
    base = base[:len(base) - node.level + (1 if is_package else 0)]
    return ".".join(base + ([node.module] if node.module else []))


def _is_module(root: Path, name: str) -> bool:
    path = root.joinpath(*name.split("."))
    return path.with_suffix(".py").is_file() or (path / "__init__.py").is_file()


def local_imports(root: Path) -> list[dict]:
    """Every import of a project module inside a function of ``root``'s packages: path, line,
    importing module, imported module, and the reason comment's match (or None)."""
    found = {}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            if "__pycache__" in path.parts:
                continue
            rel = path.relative_to(root).as_posix()
            text = path.read_text()
            lines = text.splitlines()
            module = _module_name(path, root)
            for fn in ast.walk(ast.parse(text, rel)):
                if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    continue
                for node in ast.walk(fn):
                    if isinstance(node, ast.Import):
                        names = [a.name for a in node.names]
                    elif isinstance(node, ast.ImportFrom):
                        base = _absolute(node, module, path.name == "__init__.py")
                        # `from zoo import registry` imports the module zoo.registry, `from zoo.errors import check` a name
                        names = [f"{base}.{a.name}" if _is_module(root, f"{base}.{a.name}") else base for a in node.names]
                    else:
                        continue
                    names = list(dict.fromkeys(n for n in names if n.split(".")[0] in PACKAGES))
                    if not names or (rel, node.lineno) in found:
                        continue
                    own = lines[node.lineno - 1:node.end_lineno]
                    above = lines[node.lineno - 2].strip() if node.lineno > 1 else ""
                    candidates = own + ([above] if above.startswith("#") else [])
                    reason = next((m for m in map(REASON.search, candidates) if m), None)
                    found[(rel, node.lineno)] = {"path": rel, "line": node.lineno, "importer": module,
                                                 "modules": names, "reason": reason}
    return [found[k] for k in sorted(found)]


def _where(item: dict) -> str:
    return f"{item['path']}:{item['line']} {', '.join(item['modules'])}"


@pytest.fixture(scope="module")
def imports() -> list[dict]:
    return [i for i in local_imports(ROOT) if i["path"] not in PENDING]


def test_every_local_project_import_says_why(imports):
    missing = [_where(i) for i in imports if i["reason"] is None]
    assert not missing, ("project imports inside functions without a '# local: <reason>' comment (move them to "
                         "module top, or say why they stay):\n  " + "\n  ".join(missing))


def test_the_number_of_local_imports_only_goes_down(imports):
    print(f"{len(imports)} function-local project imports (limit {MAX_LOCAL}; pending files: {sorted(PENDING) or 'none'})")
    assert len(imports) <= MAX_LOCAL, (f"{len(imports)} function-local project imports, more than {MAX_LOCAL}:\n  "
                                       + "\n  ".join(map(_where, imports)))


def test_pending_files_exist():
    assert all((ROOT / p).is_file() for p in PENDING), "a pending file is gone: drop it from PENDING"


def _help_modules() -> set[str]:
    code = ("import contextlib, io, sys\nwith contextlib.redirect_stdout(io.StringIO()):\n"
            "    from zoo.cli import main; main(['--help'])\nprint(' '.join(sorted(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin", "OMP_NUM_THREADS": "1"})
    assert out.returncode == 0, out.stderr
    return set(out.stdout.split())


def test_each_reason_holds(imports):
    """A light-entry-point import names a module ``zoo --help`` does not load; an optional one an optional library."""
    reasoned = [i for i in imports if i["reason"] is not None]
    loaded = _help_modules()
    wrong = []
    for item in reasoned:
        light, optional = item["reason"].groups()
        if light:
            free = [m for m in item["modules"] if m in loaded]
            if free:
                wrong.append(f"{_where(item)}: `zoo --help` loads {', '.join(free)} anyway: import it at module top")
        elif optional not in OPTIONAL:
            wrong.append(f"{_where(item)}: {optional} is not an optional library ({', '.join(sorted(OPTIONAL))})")
    assert not wrong, "\n  ".join(["local-import reasons that do not hold:"] + wrong)


def test_the_check_finds_an_unexplained_import(tmp_path):
    """The walk itself: nested functions, relative and multi-line imports, both comment places."""
    pkg = tmp_path / "zoo" / "sub"
    pkg.mkdir(parents=True)
    (tmp_path / "zoo" / "__init__.py").write_text("")
    (tmp_path / "zoo" / "registry.py").write_text("")
    (pkg / "__init__.py").write_text("def f():\n    from . import mod\n")
    (pkg / "mod.py").write_text(
        "import zoo.errors\n"
        "def f():\n"
        "    import json\n"
        "    from zoo.errors import ConfigError\n"
        "    # local: light entry point\n"
        "    from zoo.planar import GGCNN\n"
        "    def g():\n"
        "        from ..errors import (DataError,\n"
        "                              check)  # local: optional pybullet\n"
        "        from .other import x\n"
        "    # local: cycle zoo.a <-> zoo.b\n"
        "    import datamodules.planar as dp, os\n"
        "    # local: light entry point\n"
        "\n"
        "    from zoo import registry\n")
    found = {(i["path"], i["line"]): i for i in local_imports(tmp_path)}
    assert sorted(found) == [("zoo/sub/__init__.py", 2), ("zoo/sub/mod.py", 4), ("zoo/sub/mod.py", 6),
                             ("zoo/sub/mod.py", 8), ("zoo/sub/mod.py", 10), ("zoo/sub/mod.py", 12), ("zoo/sub/mod.py", 15)]
    # no reason: none given, a form that is not one of the two, a comment not directly above
    assert [n for n, i in sorted(found.items()) if i["reason"] is None] == [
        ("zoo/sub/__init__.py", 2), ("zoo/sub/mod.py", 4), ("zoo/sub/mod.py", 10), ("zoo/sub/mod.py", 12),
        ("zoo/sub/mod.py", 15)]
    assert found[("zoo/sub/__init__.py", 2)]["modules"] == ["zoo.sub.mod"]
    assert found[("zoo/sub/mod.py", 8)]["modules"] == ["zoo.errors"]
    assert found[("zoo/sub/mod.py", 10)]["modules"] == ["zoo.sub.other"]
    assert found[("zoo/sub/mod.py", 8)]["reason"].groups() == (None, "pybullet")
    assert found[("zoo/sub/mod.py", 6)]["reason"].groups() == ("light entry point", None)
    assert found[("zoo/sub/mod.py", 12)]["modules"] == ["datamodules.planar"]
    assert found[("zoo/sub/mod.py", 15)]["modules"] == ["zoo.registry"]
