"""Structure figures of a GraspZoo checkout: largest source files, import cycles, imports inside functions.

    python tools/arch_metrics.py [ROOT]      (ROOT: a checkout; default: this one)

Source files are the ``.py`` files of ``zoo/`` and ``datamodules/``. Import cycles are the
strongly connected components (more than one node) of grimp's import graph, at two levels: files
(modules) and packages (the first two parts of a module's name: ``zoo/planar/module.py`` belongs to
``zoo.planar``, ``zoo/cli.py`` or a package ``zoo/cli/`` is ``zoo.cli``; edges between a package and
its own ancestors, such as ``zoo/__init__.py`` re-exporting ``zoo.planar``, are left out). The graph holds every
import, at module top or inside a function, TYPE_CHECKING blocks excluded. An import inside a
function counts as project-internal when it names ``zoo`` or ``datamodules`` (or is relative).
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGES = ("zoo", "datamodules")


def source_files(root: Path) -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (root / pkg).rglob("*.py") if "__pycache__" not in p.parts)


def largest(root: Path, n: int = 10) -> list[tuple[str, int]]:
    sizes = [(str(p.relative_to(root)), len(p.read_text().splitlines())) for p in source_files(root)]
    return sorted(sizes, key=lambda t: -t[1])[:n]


def imports_in_functions(root: Path) -> list[str]:
    """``path:line module`` of every project-internal import inside a function body."""
    out = []
    for p in source_files(root):
        tree = ast.parse(p.read_text(), str(p))
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom):
                    names = ["." * node.level + (node.module or "")]
                else:
                    continue
                for name in names:
                    if name.startswith(".") or name.split(".")[0] in PACKAGES:
                        out.append(f"{p.relative_to(root)}:{node.lineno} {name}")
    return sorted(set(out))


def _sccs(nodes, edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one node (iterative Tarjan)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for start in sorted(nodes):
        if start in index:
            continue
        work = [(start, iter(sorted(edges.get(start, ()))))]
        index[start] = low[start] = counter[0]
        counter[0] += 1
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges.get(w, ())))))
                    break
                if w in on:
                    low[v] = min(low[v], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[v])
                if low[v] == index[v]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == v:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))
    return sorted(out)


def import_graph(root: Path):
    """grimp's graph of ``zoo`` and ``datamodules`` as found under ``root``."""
    import grimp

    for name in PACKAGES:
        mod = sys.modules.get(name)
        if mod is not None and root not in Path(mod.__file__).resolve().parents:
            raise RuntimeError(f"{name} is already imported from {mod.__file__}, not from {root}: "
                               f"build the graph of {root} in a fresh process")
    sys.path.insert(0, str(root))   # grimp finds the packages on sys.path: this checkout's first
    try:
        return grimp.build_graph(*PACKAGES, cache_dir=None, exclude_type_checking_imports=True)
    finally:
        sys.path.remove(str(root))


def package_of(module: str) -> str:
    """The node of ``module`` in the package graph: its first two name parts (``zoo.planar.module``
    -> ``zoo.planar``; ``zoo.cli`` -> ``zoo.cli``, whether a file or a package)."""
    return ".".join(module.split(".")[:2])


def cycles(graph) -> tuple[list[list[str]], list[list[str]]]:
    """``(file cycles, package cycles)`` as sorted strongly connected components."""
    mods = graph.modules
    edges: dict[str, set[str]] = {m: set() for m in mods}
    for m in mods:
        edges[m] = {t for t in graph.find_modules_directly_imported_by(m)}
    files = _sccs(mods, edges)
    pkg_edges: dict[str, set[str]] = {}
    for m, targets in edges.items():
        a = package_of(m)
        for t in targets:
            b = package_of(t)
            if a != b:
                pkg_edges.setdefault(a, set()).add(b)
    pkg_edges = {a: {b for b in bs if not b.startswith(a + ".") and not a.startswith(b + ".")} for a, bs in pkg_edges.items()}
    return files, _sccs(set(pkg_edges) | {b for bs in pkg_edges.values() for b in bs}, pkg_edges)


def main(argv: list[str]) -> int:
    root = Path(argv[0] if argv else Path(__file__).resolve().parents[1]).resolve()
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", "HEAD"], capture_output=True,
                             text=True).stdout.strip()
    except OSError:
        rev = "?"
    print(f"# {root} at {rev}\n\n## ten largest source files (lines)\n")
    for path, n in largest(root):
        print(f"{n:6d}  {path}")
    files, packages = cycles(import_graph(root))
    print(f"\n## import cycles between files: {len(files)}\n")
    for c in files:
        print("  " + " <-> ".join(c))
    print(f"\n## import cycles between packages: {len(packages)}\n")
    for c in packages:
        print("  " + " <-> ".join(c))
    inner = imports_in_functions(root)
    print(f"\n## project-internal imports inside functions: {len(inner)}\n")
    for line in inner:
        print("  " + line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
