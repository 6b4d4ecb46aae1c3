"""``zoo repro RUN [out=DIR] [epochs=K]``: train a ``zoo fit`` run again from its own record and compare.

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

``epochs=K`` checks the start of a long run: the re-run keeps the run's own schedule
(``trainer.max_epochs`` and with it a cosine learning rate are unchanged) and a callback stops the
trainer after its first ``K`` epochs; only the rows of epochs ``0 .. K-1`` of the CSVs that have an
``epoch`` column are compared (a column first logged later, such as the test figures, is no
difference). The final figures (``fit_summary.json``, ``test_metrics.json``) and CSVs without an
epoch column (``test_items.csv``) belong to the finished run, so they are not compared and the
re-run does not test (``test_best`` is off); the outcome says so and that only ``K`` epochs were
compared. ``K`` at or past ``trainer.max_epochs`` is a full re-run.

A run that was resumed is trained once with its final config (a changed ``trainer.max_epochs`` can
change a cosine schedule, so such a run need not repeat); a pruned sweep trial trains to its
config's end. Both are said before training.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

from zoo.cli.common import UsageError, Verb, quiet_libraries
from zoo.cli.fit import fit_run
from zoo.errors import ConfigError
from zoo.provenance import Difference, compare_csv, compare_values, read, side_by_side
from zoo.runs import RESUME_LOG, check_output_path, relocate, run_config

__all__ = ["VERB", "run", "repro_dir", "compare_runs"]

_JSONS = ("fit_summary.json", "test_metrics.json")
_OPTIONS = ("out", "epochs")


def _epochs(value: str) -> int:
    try:
        k = int(value)
    except ValueError:
        k = 0
    if k < 1 or str(k) != value.strip():
        raise ConfigError("epochs", f"must be a whole number of epochs >= 1, got {value!r}")
    return k


def _parse(argv: list[str]) -> tuple[Path, Path | None, int | None]:
    """``RUN [out=DIR] [epochs=K]`` -> ``(run, out, epochs)``; a value Hydra-quoted by ``zoo``'s path
    quoting is unquoted."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    run, out, epochs = None, None, None
    for arg in argv:
        if arg.startswith("-"):
            raise UsageError(f"unknown option {arg!r} (zoo repro RUN [out=DIR] [epochs=K])")
        key, eq, value = arg.partition("=")
        if eq:
            if key not in _OPTIONS:
                raise UsageError(f"{key}: unknown key for zoo repro (it takes the run's own config; only out=DIR and epochs=K)")
            if value[:1] in ("'", '"'):
                value = str(OverridesParser.create().parse_override(arg).value())
            if key == "out":
                out = Path(value)
            else:
                epochs = _epochs(value)
        elif run is None:
            run = Path(arg)
        else:
            raise UsageError(f"unexpected argument {arg!r} (one RUN folder, then out=DIR, epochs=K)")
    if run is None:
        raise UsageError("zoo repro needs a run folder: zoo repro RUN [out=DIR] [epochs=K]")
    return run, out, epochs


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


def _has_epoch_column(path: Path) -> bool:
    try:
        with open(path, newline="") as f:
            header = next(csv.reader(f), [])
    except OSError:
        return False
    return "epoch" in header


def compare_runs(recorded: Path, new: Path, epochs: int | None = None) -> tuple[list[tuple[str, Difference | None]], list[str]]:
    """``(file, first difference or None)`` for every CSV of either run (checkpoints aside) and for
    :data:`_JSONS`, and the files left out; the recorded JSON's paths are re-pointed to ``new`` before
    the comparison. ``epochs=K``: only the rows of the first ``K`` epochs of the CSVs with an ``epoch``
    column; the JSONs and the other CSVs are left out."""
    def csvs(root: Path) -> set[str]:
        return {str(p.relative_to(root)) for p in root.rglob("*.csv") if "checkpoints" not in p.relative_to(root).parts}

    out: list[tuple[str, Difference | None]] = []
    skipped: list[str] = []
    for rel in sorted(csvs(recorded) | csvs(new), key=lambda r: (not r.endswith("metrics.csv"), r)):
        if epochs is not None and not _has_epoch_column(recorded / rel if (recorded / rel).is_file() else new / rel):
            skipped.append(rel)
            continue
        out.append((rel, compare_csv(recorded / rel, new / rel, rel, epochs=epochs)))
    old_dir = str((_json(recorded / "fit_summary.json") or {}).get("run_dir") or recorded)
    for name in _JSONS:
        a, b = _json(recorded / name), _json(new / name)
        if a is None and b is None:
            continue
        if epochs is not None:
            skipped.append(name)
            continue
        if a is None or b is None:
            out.append((name, Difference(where=name, row=None, epoch=None, step=None, key="file",
                                         recorded="absent" if a is None else "present", new="absent" if b is None else "present")))
            continue
        a = relocate(relocate(a, old_dir, str(new)), str(recorded), str(new))
        out.append((name, compare_values(a, b, name)))
    return out, skipped


def _stop_after(epochs: int):
    """A callback that stops the trainer at the end of epoch ``epochs - 1`` (its validation and
    checkpoints done), leaving ``trainer.max_epochs`` and so the learning-rate schedule as they are."""
    import lightning as L

    class StopAfter(L.Callback):
        def on_train_epoch_end(self, trainer, pl_module) -> None:
            if trainer.current_epoch + 1 >= epochs:
                trainer.should_stop = True

    return StopAfter()


def _table(rows: list[tuple[str, str, str, bool]]) -> list[str]:
    if not rows:
        return []
    w0 = max(len("field"), *(len(r[0]) for r in rows))
    w1 = max(len("recorded"), *(len(r[1]) for r in rows))
    w2 = max(len("new"), *(len(r[2]) for r in rows))
    lines = [f"  {'field':<{w0}}  {'recorded':<{w1}}  new"]
    lines += [(f"  {k:<{w0}}  {a:<{w1}}  {b:<{w2}}" + ("  <- differs" if d else "")).rstrip() for k, a, b, d in rows]
    return lines


def _epochs_word(k: int) -> str:
    return f"{k} epoch" + ("" if k == 1 else "s")


def run(argv: list[str]) -> int:
    """``zoo repro RUN [out=DIR] [epochs=K]``: 0 when the re-run is identical to the record, 1 when it differs."""
    from omegaconf import OmegaConf

    run_path, out, epochs = _parse(argv)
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
    trainer_cfg = cfg.get("trainer") or {}
    max_epochs = trainer_cfg.get("max_epochs")
    if epochs is not None and max_epochs is not None and int(max_epochs) >= 0 and epochs >= int(max_epochs):
        print(f"zoo repro: epochs={epochs} covers the run's whole schedule (trainer.max_epochs={max_epochs}); a full re-run")
        epochs = None
    if epochs is not None and int(trainer_cfg.get("min_epochs") or 0) > epochs:
        raise ConfigError("epochs", f"the run's trainer.min_epochs={trainer_cfg.get('min_epochs')} keeps the trainer "
                                    f"from stopping after {_epochs_word(epochs)}; give epochs={trainer_cfg.get('min_epochs')} or more")
    print(f"zoo repro: training {run_path} again from its config.yaml into {new}")
    if (run_path / RESUME_LOG).is_file():
        print(f"zoo repro: {run_path} was resumed ({RESUME_LOG}); the re-run trains once with its final config")
    extra = []
    if epochs is not None:
        span = "epoch 0" if epochs == 1 else f"epochs 0-{epochs - 1}"
        print(f"zoo repro: stopping after the first {_epochs_word(epochs)} (of trainer.max_epochs={max_epochs}, schedule "
              f"unchanged); only {span} of the learning curve are compared"
              + ("; no test of the best checkpoint (test_best is off)" if cfg.get("test_best") else ""))
        cfg.test_best = False
        extra.append(_stop_after(epochs))
    elif not (run_path / "fit_summary.json").is_file():
        print(f"zoo repro: {run_path} has no fit_summary.json (it did not finish, or a sweep pruned it); "
              "the re-run trains to its config's end")
    quiet_libraries()
    fit_run(cfg, {}, extra_callbacks=extra)
    results, skipped = compare_runs(run_path, new, epochs)
    different = [d for _, d in results if d is not None]
    scope = "" if epochs is None else f" over the first {_epochs_word(epochs)}"
    for name, diff in results:
        print(f"{name}: identical{scope}" if diff is None else diff.line())
    if skipped:
        print(f"not compared (they hold the finished run, not its first {_epochs_word(epochs)}): {', '.join(skipped)}")
    rows = side_by_side(read(run_path), read(new))
    print("code and libraries (recorded run, re-run):")
    print("\n".join(_table(rows)) if rows else "  (no provenance.json in either run)")
    verdict = "identical" if not different else "different"
    if epochs is not None:
        verdict += f" (compared the first {_epochs_word(epochs)} only)"
    print(f"zoo repro: {verdict}" + (f": {different[0].line()}" if different else "") + f" (re-run: {new})")
    record = {"of": str(run_path), "identical": not different, "epochs": epochs,
              "compared": {name: (None if d is None else dict(d)) for name, d in results}, "not_compared": skipped,
              "provenance": [{"field": k, "recorded": a, "new": b, "differs": d} for k, a, b, d in rows]}
    (new / "repro.json").write_text(json.dumps(record, indent=2, default=str))
    return 0 if not different else 1


VERB = Verb(
    name="repro",
    help="train a fit run again from its own record and compare curves, figures, commits and versions",
    run=run,
    usage="zoo repro RUN [out=DIR] [epochs=K]",
    options="""options:
  RUN             a zoo fit run folder (config.yaml; a sweep trial's folder too)
  out=DIR         where the re-run goes (default: RUN-repro next to RUN; must be new or empty)
  epochs=K        stop the re-run after its first K epochs (its schedule unchanged) and compare only
                  those epochs' rows of the learning curve (no final figures, no test)
Exit status 0 when the re-run's learning curve and final figures (with epochs=K: the first K epochs'
rows) equal the record's bit for bit, 1 otherwise.""",
    examples=("zoo repro checkpoints/ggcnn/20250101-120000",
              "zoo repro sweeps/runs/gaussian_ablation/trial-0003 out=/tmp/trial-0003-today",
              "zoo repro studies/gaussian_ablation/records/runs/trial-0000 out=/tmp/repro epochs=2"),
)
