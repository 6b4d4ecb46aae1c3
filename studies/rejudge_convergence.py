"""Every committed study trial judged again under today's plateau rule, from its own records.

A trial's ``records/runs/trial-NNNN/convergence.json`` holds its validation history and the rule it
stopped under; its ``config.yaml`` holds the learning-rate schedule. This script replays the history
through :func:`zoo.callbacks.plateau_check` with the rule of ``configs/callbacks/study.yaml`` (the
trial's own ``min_delta``, ``patience`` and ``min_epochs``; the new ``trend_window`` and
``lr_fraction``), with the schedule's learning-rate share after each epoch computed from the config
(:func:`zoo.callbacks.cosine_lr_ratio`). A trial **passes** when the new rule holds at some
validation no later than the one it stopped after (it would have stopped there, or earlier); it
**fails** when the new rule never held up to its stop: it stopped while still rising, on a span of
exactly one point, or early in its schedule, and what it would have reached is not known.

    python studies/rejudge_convergence.py            # prints the table; --write updates studies/convergence_rejudged.md
"""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import yaml

from zoo.callbacks import cosine_lr_ratio, plateau_check

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "studies" / "convergence_rejudged.md"


def new_rule() -> dict:
    cfg = yaml.safe_load((ROOT / "configs" / "callbacks" / "study.yaml").read_text())["plateau"]
    return {"trend_window": int(cfg["trend_window"]), "lr_fraction": cfg["lr_fraction"]}


def judge(config: dict, record: dict, rule: dict) -> dict:
    """The new rule over one trial's record: ``passes``, the epoch it would have stopped after, and why
    not at the recorded stop when it fails."""
    old = record["rule"]
    monitor = old["monitor"]
    optim = config["model"]["optim"]
    max_epochs = int(config["trainer"]["max_epochs"])
    cosine = optim.get("scheduler") == "cosine"
    values, stop_at, reason = [], None, ""
    for h in record["history"]:
        epoch = int(h["epoch"])
        values.append(float(h[monitor]))
        ratio = cosine_lr_ratio(epoch, max_epochs, float(optim.get("min_lr_ratio", 0.0))) if cosine else None
        ok, reason = plateau_check(values, min_delta=old["min_delta"], patience=old["patience"],
                                   trend_window=rule["trend_window"], lr_ratio=ratio, lr_fraction=rule["lr_fraction"])
        if epoch + 1 >= int(old["min_epochs"]) and ok:
            stop_at = epoch
            break
    last = record["history"][-1]
    lr_last = (cosine_lr_ratio(int(last["epoch"]), max_epochs, float(optim.get("min_lr_ratio", 0.0))) if cosine else None)
    # each condition alone at the recorded stop: which of them the trial failed
    kw = dict(min_delta=old["min_delta"], patience=old["patience"])
    failed = [name for name, ok in (
        ("span", plateau_check(values, trend_window=old["patience"], **kw)[0]),
        ("trend", _trend_only(values, old["min_delta"], rule["trend_window"])),
        ("lr", lr_last is None or rule["lr_fraction"] is None or lr_last <= rule["lr_fraction"])) if not ok]
    return {"passes": stop_at is not None, "new_stop": stop_at, "old_stop": record.get("stopped_epoch"),
            "old_converged": record.get("converged"), "last_value": float(last[monitor]),
            "best_value": max(float(h[monitor]) for h in record["history"]),
            "lr_at_stop": lr_last, "failed": [] if stop_at is not None else failed,
            "why": "" if stop_at is not None else reason}


def _trend_only(values, min_delta: float, window: int) -> bool:
    """Whether the trend of the last ``window`` values alone rises by less than ``min_delta``
    (the span condition set aside: a span of the whole window)."""
    ok, why = plateau_check(values, min_delta=min_delta, patience=2, trend_window=window)
    return ok or not why.startswith("rising")


def trial_names(study_dir: Path) -> dict[int, tuple[str, str]]:
    """trial number -> (config, seed) from the study's trials.csv."""
    path = study_dir / "trials.csv"
    if not path.is_file():
        return {}
    with path.open(newline="") as f:
        return {int(r["number"]): (r.get("config", ""), r.get("seed", "")) for r in csv.DictReader(f)}


def rejudge(root: Path = ROOT) -> list[dict]:
    rule, rows = new_rule(), []
    for records in sorted(root.glob("studies/*/records")):
        study_dir = records.parent
        names = trial_names(study_dir)
        for conv in sorted(records.glob("runs/trial-*/convergence.json")):
            run = conv.parent
            number = int(run.name.split("-")[1])
            config = yaml.safe_load((run / "config.yaml").read_text())
            row = judge(config, json.loads(conv.read_text()), rule)
            row.update(study=study_dir.name, trial=number, config=names.get(number, ("", ""))[0],
                       seed=names.get(number, ("", ""))[1])
            rows.append(row)
    return rows


def markdown(rows: list[dict]) -> str:
    rule = new_rule()
    lines = ["# Committed study trials judged again under today's plateau rule",
             "",
             "Made by `python studies/rejudge_convergence.py --write` from `studies/*/records/` (see its docstring).",
             f"Rule: the trial's own span (`min_delta`, `patience`) and `min_epochs`; a least-squares trend over the last "
             f"{rule['trend_window']} validations rising by less than `min_delta`; no stop while the cosine schedule's "
             f"learning rate is above {rule['lr_fraction']} of its start. Spans are compared in millionths.",
             "A trial passes when the rule holds at a validation no later than the one it stopped after.",
             "A failing trial fails one or more conditions at its stop: the span (exactly one point), the trend "
             "(still rising), the learning rate (early in the schedule).",
             "", "| study | trials | pass | fail | fail: span | fail: trend | fail: learning rate |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    studies = sorted({r["study"] for r in rows})
    for s in studies:
        sub = [r for r in rows if r["study"] == s]
        count = {c: sum(c in r["failed"] for r in sub) for c in ("span", "trend", "lr")}
        lines.append(f"| {s} | {len(sub)} | {sum(r['passes'] for r in sub)} | {sum(not r['passes'] for r in sub)} | "
                     f"{count['span']} | {count['trend']} | {count['lr']} |")
    lines += ["", "Trials that fail (stopped before the new rule held):", "",
              "| study | trial | config | seed | stopped after epoch | lr share then | last / best val | conditions failed | first reason |",
              "|---|---:|---|---:|---:|---:|---|---|---|"]
    for r in rows:
        if not r["passes"]:
            lr = "" if r["lr_at_stop"] is None else f"{r['lr_at_stop']:.2f}"
            lines.append(f"| {r['study']} | {r['trial']} | {r['config']} | {r['seed']} | {r['old_stop']} | {lr} | "
                         f"{r['last_value']:.3f} / {r['best_value']:.3f} | {', '.join(r['failed'])} | {r['why']} |")
    lines += ["", "Trials that pass, with the epoch the new rule would have stopped after:", "",
              "| study | trial | config | seed | stopped after | new rule stops after |", "|---|---:|---|---:|---:|---:|"]
    for r in rows:
        if r["passes"]:
            lines.append(f"| {r['study']} | {r['trial']} | {r['config']} | {r['seed']} | {r['old_stop']} | {r['new_stop']} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help=f"write {OUT.relative_to(ROOT)}")
    args = ap.parse_args(argv)
    text = markdown(rejudge())
    if args.write:
        OUT.write_text(text)
    sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
