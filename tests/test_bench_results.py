"""benchmarks/run_all.py: `--only` refreshes the sections it ran and keeps every other one."""
import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _run_all(tmp_path, monkeypatch):
    spec = importlib.util.spec_from_file_location("run_all_under_test", ROOT / "benchmarks" / "run_all.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    monkeypatch.setattr(mod, "RESULTS", tmp_path / "RESULTS.md")
    monkeypatch.setattr(mod, "PICTURES", tmp_path / "results")
    return mod


def _run(mod, name, tmp_path, value):
    rec = tmp_path / f"{name}.json"
    rec.write_text(json.dumps({"benchmark": name, "value": value}))
    return {"name": name, "what": mod.BENCHMARKS[name][0], "command": f"python {name}.py", "wall_s": 3.0,
            "rc": 0, "started": 0.0, "files": [rec], "log": ""}


def test_only_replaces_its_sections_and_keeps_the_others(tmp_path, monkeypatch):
    mod = _run_all(tmp_path, monkeypatch)
    names = list(mod.BENCHMARKS)[:3]
    mod.write_results([_run(mod, n, tmp_path, f"first-{n}") for n in names], full=False)
    first = mod.RESULTS.read_text()
    assert all(f"first-{n}" in first for n in names)

    mod.write_results([_run(mod, names[1], tmp_path, "second")], full=False, merge=True)
    text = mod.RESULTS.read_text()
    assert "second" in text and f"first-{names[1]}" not in text       # refreshed
    assert f"first-{names[0]}" in text and f"first-{names[2]}" in text  # kept, in the original order
    assert text.index(f"## {names[0]}") < text.index(f"## {names[1]}") < text.index(f"## {names[2]}")
    assert text.count("## Summary") == 1 and text.count("## Machine") == 1
    assert sum(ln.startswith("| [") for ln in text.splitlines()) == 3   # one summary row per benchmark
    assert f"--only {names[1]}" in text

    # a second refresh replaces the first refresh's note instead of adding to it
    mod.write_results([_run(mod, names[2], tmp_path, "third")], full=False, merge=True)
    text = mod.RESULTS.read_text()
    assert text.count("Refreshed on") == 1 and "third" in text and "second" in text


def test_without_merge_the_file_holds_only_what_ran(tmp_path, monkeypatch):
    mod = _run_all(tmp_path, monkeypatch)
    names = list(mod.BENCHMARKS)[:2]
    mod.write_results([_run(mod, n, tmp_path, n) for n in names], full=False)
    mod.write_results([_run(mod, names[0], tmp_path, "only")], full=False)
    text = mod.RESULTS.read_text()
    assert f"## {names[1]}" not in text and "only" in text
