"""The layering rules of ARCHITECTURE.md as tests: import-linter's contracts (pyproject.toml) and
grimp's import graph (no cycle between files or packages).

Each contract runs on this checkout; a copy of the tree with one forbidden import added shows that
the contracts do fail when the rule is broken.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

import arch_metrics  # noqa: E402

# contract ids (pyproject.toml), all met
CONTRACTS = ("leaves", "metrics", "data", "data-acyclic", "hydra", "registry-edge", "runs-below-cli", "zoo-acyclic")

_LINT = """
import contextlib, io, json, sys
from importlinter.cli import lint_imports
out = {}
for cid in sys.argv[2:]:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = lint_imports(config_filename="pyproject.toml", limit_to_contracts=(cid,), no_cache=True, no_logo=True)
    out[cid] = {"kept": rc == 0, "report": buf.getvalue()}
open(sys.argv[1], "w").write(json.dumps(out))
"""


def lint(root: Path, contracts, tmp: Path) -> dict[str, dict]:
    """Run import-linter's ``contracts`` on the tree at ``root`` in a fresh process (so that the
    tree's own packages are the ones analysed); ``{id: {"kept": bool, "report": text}}``."""
    result = tmp / f"lint-{os.getpid()}-{len(list(tmp.iterdir()))}.json"
    env = {**os.environ, "PYTHONPATH": str(root)}
    proc = subprocess.run([sys.executable, "-c", _LINT, str(result), *contracts], cwd=root, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(result.read_text())


@pytest.fixture(scope="module")
def checkout_lint(tmp_path_factory):
    return lint(ROOT, CONTRACTS, tmp_path_factory.mktemp("lint"))


@pytest.mark.parametrize("contract", CONTRACTS)
def test_import_contract_is_kept(checkout_lint, contract):
    res = checkout_lint[contract]
    assert res["kept"], res["report"][-3000:]


def _copy_tree(dst: Path) -> Path:
    for name in ("zoo", "datamodules"):
        shutil.copytree(ROOT / name, dst / name, ignore=shutil.ignore_patterns("__pycache__", "assets"))
    shutil.copy(ROOT / "pyproject.toml", dst / "pyproject.toml")
    return dst


def _append(path: Path, line: str) -> None:
    path.write_text(path.read_text() + f"\n{line}\n")


def test_contracts_fail_when_a_forbidden_import_is_added(tmp_path):
    tree = _copy_tree(tmp_path / "tree")
    _append(tree / "datamodules" / "planar" / "base.py", "import zoo.planar  # noqa")            # data -> model
    _append(tree / "zoo" / "geometry" / "iou.py", "from zoo.errors import DataError  # noqa")     # leaf -> project
    _append(tree / "zoo" / "metrics" / "rectangle.py", "import datamodules.splits  # noqa")       # metrics -> data
    _append(tree / "datamodules" / "splits.py", "import datamodules.planar.datamodule  # noqa")   # a cycle
    _append(tree / "zoo" / "planar" / "targets.py", "import omegaconf  # noqa")                   # Hydra outside zoo.cli
    _append(tree / "zoo" / "hparams.py", "import zoo.planar.hparams  # noqa")                     # zoo package cycle
    _append(tree / "zoo" / "hparams.py", "from zoo.registry import get  # noqa")                  # groups -> registry
    _append(tree / "zoo" / "tog" / "sampler.py", "from zoo.registry import get  # noqa")         # thread -> registry
    _append(tree / "zoo" / "runs" / "folders.py", "from zoo.cli.common import Verb  # noqa")      # run library -> CLI
    res = lint(tree, CONTRACTS, tmp_path)
    assert {cid: r["kept"] for cid, r in res.items()} == {cid: False for cid in CONTRACTS}
    assert "datamodules.planar.base -> zoo.planar" in res["data"]["report"]
    assert "zoo.geometry.iou -> zoo.errors" in res["leaves"]["report"]
    assert all(f"{m} -> zoo.registry" in res["registry-edge"]["report"] for m in ("zoo.hparams", "zoo.tog.sampler"))
    assert "zoo.runs.folders -> zoo.cli.common" in res["runs-below-cli"]["report"]
    # the untouched copy keeps them all: the failures above come from the added lines alone
    clean = lint(_copy_tree(tmp_path / "clean"), CONTRACTS, tmp_path)
    assert all(r["kept"] for r in clean.values()), {cid: r["report"][-1500:] for cid, r in clean.items()}


@pytest.fixture(scope="module")
def graph_cycles():
    return arch_metrics.cycles(arch_metrics.import_graph(ROOT))


def test_no_import_cycle_touches_the_data_layer_or_the_leaves(graph_cycles):
    files, packages = graph_cycles
    low = ("datamodules", "zoo.geometry", "zoo.metrics", "zoo.errors", "zoo.imaging")
    touching = [c for c in files + packages if any(m == p or m.startswith(p + ".") for m in c for p in low)]
    assert not touching, touching


def test_no_import_cycle_between_files(graph_cycles):
    files, _ = graph_cycles
    assert not files, files


def test_no_import_cycle_between_packages(graph_cycles):
    _, packages = graph_cycles
    assert not packages, packages


def test_cycle_finder_sees_a_cycle():
    a_b = arch_metrics._sccs({"a", "b", "c", "d"}, {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}})
    assert a_b == [["a", "b", "c"]]
    assert arch_metrics._sccs({"a", "b"}, {"a": {"b"}}) == []


# -- zoo.sweep knows no thread: the report plug-ins (zoo.sweep.plugins, zoo.registry.REPORTS) --------
def test_sweep_imports_no_thread_and_the_contract_fails_when_it_does(tmp_path):
    kept = lint(ROOT, ("sweep",), tmp_path)["sweep"]
    assert kept["kept"], kept["report"][-3000:]
    tree = _copy_tree(tmp_path / "tree")
    _append(tree / "zoo" / "sweep" / "seeds.py", "import zoo.tog.report  # noqa")         # sweep -> a thread's plug-in
    broken = lint(tree, ("sweep",), tmp_path)["sweep"]
    assert not broken["kept"] and "zoo.sweep.seeds -> zoo.tog.report" in broken["report"]


def test_report_plugins_import_nothing_of_sweep():
    from zoo.registry import REPORTS

    graph = arch_metrics.import_graph(ROOT)
    for module in REPORTS.values():
        assert module in graph.modules, module
        assert graph.find_shortest_chain(importer=module, imported="zoo.sweep", as_packages=True) is None, module


# -- the synthetic geometry (datamodules.geometry) below its importers -------------------------------
GEOMETRY_CONTRACTS = ("geometry-importers", "geometry")


def test_geometry_contracts_are_kept_and_fail_when_broken(tmp_path):
    kept = lint(ROOT, GEOMETRY_CONTRACTS, tmp_path)
    assert all(r["kept"] for r in kept.values()), {cid: r["report"][-3000:] for cid, r in kept.items()}
    tree = _copy_tree(tmp_path / "tree")
    _append(tree / "zoo" / "sim" / "metric.py", "import datamodules.planar.synthetic  # noqa")         # sim -> a source
    _append(tree / "zoo" / "tog" / "scenes.py", "from datamodules.tog.synthetic import tog_split  # noqa")  # scenes -> a source
    _append(tree / "zoo" / "ortho" / "grasps.py", "import datamodules.planar.shapes  # noqa")         # ortho -> the old shapes
    _append(tree / "datamodules" / "geometry" / "shapes.py", "import datamodules.splits  # noqa")      # geometry -> data
    _append(tree / "datamodules" / "geometry" / "views.py", "import lightning  # noqa")                # geometry -> Lightning
    broken = lint(tree, GEOMETRY_CONTRACTS, tmp_path)
    assert not any(r["kept"] for r in broken.values())
    report = broken["geometry-importers"]["report"]
    for chain in ("zoo.sim.metric -> datamodules.planar.synthetic", "zoo.tog.scenes -> datamodules.tog.synthetic",
                  "zoo.ortho.grasps -> datamodules.planar.shapes"):
        assert chain in report, report[-3000:]
    report = broken["geometry"]["report"]
    assert "datamodules.geometry.shapes -> datamodules.splits" in report, report[-3000:]
    assert "datamodules.geometry.views -> lightning" in report, report[-3000:]


def test_geometry_imports_load_no_dataset_module():
    """Importing the geometry loads neither a DataModule package nor Lightning (the data layer's
    package ``datamodules`` itself imports nothing)."""
    code = ("import sys, datamodules.geometry.planar_scenes, datamodules.geometry.tog_objects; "
            "print(sorted(m for m in sys.modules if m == 'lightning' or m.startswith(('datamodules.planar', "
            "'datamodules.tog', 'datamodules.objects'))))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.strip() == "[]", proc.stdout
