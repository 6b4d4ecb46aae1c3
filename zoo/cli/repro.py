"""``zoo repro RUN [out=DIR]``: train a ``zoo fit`` run again from its own record and compare.

The config is the run's (``RUN/config.yaml`` with the changes of its resumes,
:func:`zoo.runs.run_config`), its paths re-pointed from ``RUN`` to the new folder, trained from
scratch into ``out=DIR`` (default: ``RUN-repro`` next to the run, ``RUN-repro-1``, ... when taken).
Then every CSV of the run (the learning curve ``logs/metrics.csv``, a tested run's ``test_items.csv``)
is compared cell by cell as written, and ``fit_summary.json`` / ``test_metrics.json`` (final
validation and test figures, epochs, checkpoint names) value by value, exactly: the outcome is
"identical" or, per file, the first epoch, step and metric that differ with the recorded and new
values. The two runs' ``provenance.json`` (commit, dirty tree, library versions, threads, machine)
are printed side by side with the differences marked, and the outcome is saved as
``repro.json`` in the new folder. Exit status 0 when identical, 1 when different.

A run that was resumed is trained once with its final config (a changed ``trainer.max_epochs`` can
change a cosine schedule, so such a run need not repeat); a pruned sweep trial trains to its
config's end. Both are said before training.
"""
from __future__ import annotations

import json
from pathlib import Path

from zoo.cli.common import UsageError, Verb, quiet_libraries
from zoo.cli.fit import fit_run
from zoo.errors import ConfigError
from zoo.provenance import Difference, compare_csv, compare_values, read, side_by_side
from zoo.runs import RESUME_LOG, check_output_path, relocate, run_config

__all__ = ["VERB", "run", "repro_dir", "compare_runs"]

_JSONS = ("fit_summary.json", "test_metrics.json")
_OPTIONS = ("out",)


def _parse(argv: list[str]) -> tuple[Path, Path | None]:
    """``RUN [out=DIR]`` -> ``(run, out)``; a value Hydra-quoted by ``zoo``'s path quoting is unquoted."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    run, out = None, None
    for arg in argv:
        if arg.startswith("-"):
            raise UsageError(f"unknown option {arg!r} (zoo repro RUN [out=DIR])")
        key, eq, value = arg.partition("=")
        if eq:
            if key not in _OPTIONS:
                raise UsageError(f"{key}: unknown key for zoo repro (it takes the run's own config; only out=DIR)")
            if value[:1] in ("'", '"'):
                value = str(OverridesParser.create().parse_override(arg).value())
            out = Path(value)
        elif run is None:
            run = Path(arg)
        else:
            raise UsageError(f"unexpected argument {arg!r} (one RUN folder, then out=DIR)")
    if run is None:
        raise UsageError("zoo repro needs a run folder: zoo repro RUN [out=DIR]")
    return run, out


def repro_dir(run: Path) -> Path:
    """``RUN-repro`` next to ``run``, or ``RUN-repro-1``, ``-2``, ... when taken (not created)."""
    path = run.parent / f"{run.name}-repro"
    k = 1
    while path.exists():
        path = run.parent / f"{run.name}-repro-{k}"
        k += 1
    return path


def _check_run(run: Path) -> None:
    if not run.is_dir():
        raise ConfigError("RUN", f"run folder not found: {run}")
    if not (run / "config.yaml").is_file():
        other = sorted(p.name for p in run.glob("*_config.yaml"))
        raise ConfigError("RUN", f"{run} is not a zoo fit run folder (no config.yaml"
                          + (f"; it holds {', '.join(other)}" if other else "") + "); zoo repro re-runs zoo fit runs")


def _json(path: Path) -> dict | None:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def compare_runs(recorded: Path, new: Path) -> list[tuple[str, Difference | None]]:
    """``(file, first difference or None)`` for every CSV of either run (checkpoints aside) and for
    :data:`_JSONS`; the recorded JSON's paths are re-pointed to ``new`` before the comparison."""
    def csvs(root: Path) -> set[str]:
        return {str(p.relative_to(root)) for p in root.rglob("*.csv") if "checkpoints" not in p.relative_to(root).parts}

    out: list[tuple[str, Difference | None]] = []
    for rel in sorted(csvs(recorded) | csvs(new), key=lambda r: (not r.endswith("metrics.csv"), r)):
        out.append((rel, compare_csv(recorded / rel, new / rel, rel)))
    old_dir = str((_json(recorded / "fit_summary.json") or {}).get("run_dir") or recorded)
    for name in _JSONS:
        a, b = _json(recorded / name), _json(new / name)
        if a is None and b is None:
            continue
        if a is None or b is None:
            out.append((name, Difference(where=name, row=None, epoch=None, step=None, key="file",
                                         recorded="absent" if a is None else "present", new="absent" if b is None else "present")))
            continue
        a = relocate(relocate(a, old_dir, str(new)), str(recorded), str(new))
        out.append((name, compare_values(a, b, name)))
    return out


def _table(rows: list[tuple[str, str, str, bool]]) -> list[str]:
    if not rows:
        return []
    w0 = max(len("field"), *(len(r[0]) for r in rows))
    w1 = max(len("recorded"), *(len(r[1]) for r in rows))
    w2 = max(len("new"), *(len(r[2]) for r in rows))
    lines = [f"  {'field':<{w0}}  {'recorded':<{w1}}  new"]
    lines += [(f"  {k:<{w0}}  {a:<{w1}}  {b:<{w2}}" + ("  <- differs" if d else "")).rstrip() for k, a, b, d in rows]
    return lines


def run(argv: list[str]) -> int:
    """``zoo repro RUN [out=DIR]``: 0 when the re-run is identical to the record, 1 when it differs."""
    from omegaconf import OmegaConf

    run_path, out = _parse(argv)
    _check_run(run_path)
    new = out if out is not None else repro_dir(run_path)
    check_output_path(new, "out", directory=True)
    if new.exists() and any(new.iterdir()):
        raise ConfigError("out", f"{new} exists and is not empty; give a new folder")
    if new.resolve() == run_path.resolve():
        raise ConfigError("out", f"{new} is the run itself; give a new folder")
    cfg = run_config(run_path)
    tree = relocate(OmegaConf.to_container(cfg, resolve=False), str(run_path), str(new))
    cfg = OmegaConf.create(tree)
    cfg.run_dir, cfg.ckpt_path, cfg.resume = str(new), None, None
    for node in (cfg.get("logger") or {}).values():
        if node is not None and "resume_ckpt" in node:
            node.resume_ckpt = None
    print(f"zoo repro: training {run_path} again from its config.yaml into {new}")
    if (run_path / RESUME_LOG).is_file():
        print(f"zoo repro: {run_path} was resumed ({RESUME_LOG}); the re-run trains once with its final config")
    if not (run_path / "fit_summary.json").is_file():
        print(f"zoo repro: {run_path} has no fit_summary.json (it did not finish, or a sweep pruned it); "
              "the re-run trains to its config's end")
    quiet_libraries()
    fit_run(cfg, {})
    results = compare_runs(run_path, new)
    different = [d for _, d in results if d is not None]
    for name, diff in results:
        print(f"{name}: identical" if diff is None else diff.line())
    rows = side_by_side(read(run_path), read(new))
    print("code and libraries (recorded run, re-run):")
    print("\n".join(_table(rows)) if rows else "  (no provenance.json in either run)")
    verdict = "identical" if not different else "different"
    print(f"zoo repro: {verdict}" + (f": {different[0].line()}" if different else "") + f" (re-run: {new})")
    record = {"of": str(run_path), "identical": not different,
              "compared": {name: (None if d is None else dict(d)) for name, d in results},
              "provenance": [{"field": k, "recorded": a, "new": b, "differs": d} for k, a, b, d in rows]}
    (new / "repro.json").write_text(json.dumps(record, indent=2, default=str))
    return 0 if not different else 1


VERB = Verb(
    name="repro",
    help="train a fit run again from its own record and compare curves, figures, commits and versions",
    run=run,
    usage="zoo repro RUN [out=DIR]",
    options="""options:
  RUN             a zoo fit run folder (config.yaml; a sweep trial's folder too)
  out=DIR         where the re-run goes (default: RUN-repro next to RUN; must be new or empty)
Exit status 0 when the re-run's learning curve and final figures equal the record's bit for bit, 1 otherwise.""",
    examples=("zoo repro checkpoints/ggcnn/20250101-120000",
              "zoo repro sweeps/runs/gaussian_ablation/trial-0003 out=/tmp/trial-0003-today"),
)
