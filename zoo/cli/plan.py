"""``zoo plan ckpt=PATH [overrides]`` and ``zoo plan report [overrides]`` (``report=true`` is the same).

Composes ``configs/plan.yaml``, builds the occluded scenes (``scenes.*``), the Affordance-VP
planner (``planner.*``) and the pipeline (``pipeline.*``, ``uncertainty.*``), loads the TOG
checkpoint unless both the affordance and the scorer are the oracle, and runs every scene.

Plain ``zoo plan`` runs Affordance-VP only (and the 0-view result) and prints one row per scene:
the executed grasp, its score, success after each view and the latency split. ``report`` runs
every planner of ``pipeline.planners`` and writes to the run directory
``plan_report.md`` (success per object-task pair and planner after 0, 1, 2 extra views, an
overall row, latency), ``plan_report.json`` (the same numbers), ``plan_results.json`` (every
scene, planner and view) and ``images/<scene>.png`` for the first ``images`` scenes (the
affordance field, the target region and the candidate / chosen cameras), and per scene family
(``scenes.family``) ``plan_table.csv`` (success per family, object-task pair, planner and extra
views, with how often the uncertainty baseline and Affordance-VP chose different views) and
``plan_sign_tests.csv`` (sign tests between every two planners). ``zoo plan report
results=RUN/plan_results.json`` rebuilds a run's report files from its per-scene results. A bad
value is a one-line error naming the key, exit status 2.
"""
from __future__ import annotations

import json
import time
import warnings
from pathlib import Path

import torch

from zoo.cli.common import Verb, compose_verb, quiet_libraries
from zoo.errors import ConfigError
from zoo.runs import check_output_path, load_checkpoint, new_run_dir, write_run_config

__all__ = ["VERB", "run", "load_tog_model"]


def load_tog_model(path, device: str = "cpu"):
    """A zoo TOG checkpoint -> model in eval mode; ``ConfigError("ckpt", ...)`` if missing or of another thread."""
    model = load_checkpoint(path, "tog", "plan", device)
    if not callable(getattr(model, "score", None)):
        raise ConfigError("ckpt", f"{path} holds a TOG model without score ({model.zoo_name}); zoo plan needs a TOG model (tog_v2)")
    return model


def _plain(node):
    from omegaconf import OmegaConf

    return OmegaConf.to_container(node, resolve=True) if node is not None else {}


def _scene_png(out: Path, extra: dict, title: str) -> None:
    """PNG of the first plan of a scene: affordance field, target region, candidate and chosen cameras."""
    import cv2

    from zoo.viz import draw_view_plan  # local: light entry point

    det = extra.get("details")
    if det is None:
        return
    pts = extra["points"]
    img = draw_view_plan(pts, det["affordance"], det["target"], pts[det["cluster"]["target_index"]], det["positions"],
                         det["positions"][det["chosen"]], extra["occluders"], det["loss"], title=title)
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), img)


def run(argv: list[str]) -> int:
    """``zoo plan [report] [overrides]``: the sub-verb ``report`` and ``report=true`` are the same run."""
    argv = list(argv)
    report_verb = bool(argv) and argv[0] == "report"
    if report_verb:
        argv = argv[1:]
    cfg, _, _ = compose_verb(argv, "plan")
    if cfg is None:
        return 0
    from omegaconf import open_dict

    from zoo.tog.plan_pipeline import PlanPipeline, check_options, markdown_report, summarise  # local: light entry point
    from zoo.tog.scenes import SceneGenerator  # local: light entry point
    from zoo.tog.viewplan import AffordanceVP  # local: light entry point

    report = report_verb or bool(cfg.report)
    if cfg.get("results"):
        return _rebuild(Path(str(cfg.results)))
    if not 0.0 < float(cfg.differ_deg) < 180.0:
        raise ConfigError("differ_deg", f"must be in (0, 180) degrees, got {cfg.differ_deg!r}")
    for key in ("images", "threads"):
        if not isinstance(cfg[key], int) or cfg[key] < 0:
            raise ConfigError(key, f"must be an int >= 0, got {cfg[key]!r}")
    planner = AffordanceVP(**_plain(cfg.planner))
    scenes_gen = SceneGenerator(**_plain(cfg.scenes))
    popts = _plain(cfg.pipeline)
    if not report:
        popts["planners"] = ["affordance_vp"]
    check_options(popts, _plain(cfg.uncertainty))   # every value checked before a checkpoint is loaded
    needs_model = popts.get("affordance") == "model" or popts.get("scorer") == "model"
    if needs_model and not cfg.ckpt:
        raise ConfigError("ckpt", "zoo plan needs ckpt=PATH to a TOG-v2 checkpoint (or pipeline.affordance=oracle pipeline.scorer=oracle)")
    check_output_path(cfg.run_dir or cfg.runs_root, "run_dir" if cfg.run_dir else "runs_root", directory=True)
    quiet_libraries()
    model = load_tog_model(cfg.ckpt, cfg.device) if needs_model else None
    if model is not None:
        torch.set_grad_enabled(False)
        if cfg.threads:
            torch.set_num_threads(int(cfg.threads))
    pipe = PlanPipeline(planner, model, seed=int(cfg.seed), uncertainty=_plain(cfg.uncertainty), **popts)
    keys = scenes_gen.keys()
    if not keys:
        raise ConfigError("scenes", "no scene: no (class, task) pair of scenes.classes x scenes.tasks is afforded with a positive grasp")
    with open_dict(cfg):
        cfg.name = cfg.name or ("plan-report" if report else "plan")
        if cfg.run_dir is None:
            cfg.run_dir = str(new_run_dir(Path(cfg.runs_root), cfg.name))
    run_dir = Path(cfg.run_dir)
    write_run_config(cfg, "plan")

    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    console = Console(stderr=True)
    results, t0 = [], time.perf_counter()
    images = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # planner fallbacks are recorded per step instead
        with Progress(TextColumn("[bold]plan"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), console=console,
                      disable=not cfg.progress) as bar:
            task = bar.add_task("plan", total=len(keys))
            for i, key in enumerate(keys):
                scene = scenes_gen.scene(*key)
                res = pipe.run_scene(scene, i)
                if images < cfg.images and "affordance_vp" in res["extras"]:
                    step = res["planners"]["affordance_vp"]
                    title = f"{scene.scene_id}: success " + " -> ".join(str(int(s["success"])) for s in step)
                    _scene_png(run_dir / "images" / f"{scene.scene_id}.png", res["extras"]["affordance_vp"], title)
                    images += 1
                res.pop("extras", None)
                results.append(res)
                bar.update(task, advance=1)
    wall = time.perf_counter() - t0
    summary = summarise(results, int(popts.get("extra_views", 2)), float(cfg.differ_deg))
    summary.update(differ_deg=float(cfg.differ_deg), wall_s=wall, ckpt=str(cfg.ckpt) if cfg.ckpt else None, affordance=popts.get("affordance"),
                   scorer=popts.get("scorer"), fusion=popts.get("fusion"), planner=planner.config(),
                   scene_family=str(cfg.scenes.get("family", "default")), scene_split=str(cfg.scenes.get("split", "eval")))
    (run_dir / "plan_results.json").write_text(json.dumps(results, indent=1))
    header = (f"# Affordance-VP view planning: {len(results)} scenes ({summary['scene_split']} split, family "
              f"{summary['scene_family']}), affordance={summary['affordance']}, "
              f"scorer={summary['scorer']}, fusion={summary['fusion']}" + (f", ckpt={cfg.ckpt}" if cfg.ckpt else ""))
    md = markdown_report(summary, header)
    if report:
        (run_dir / "plan_report.json").write_text(json.dumps(summary, indent=1))
        (run_dir / "plan_report.md").write_text(md)
        write_csvs(run_dir, summary)
    _print(summary, results, report, console)
    print(f"run directory: {run_dir}")
    return 0


def _rebuild(path: Path) -> int:
    """``results=RUN/plan_results.json``: recompute ``plan_report.json`` / ``.md`` in that run
    directory from the per-scene results (no scene is run again)."""
    from rich.console import Console

    from zoo.tog.plan_pipeline import markdown_report, summarise  # local: light entry point

    if not path.is_file():
        raise ConfigError("results", f"not a file: {path}")
    try:
        results = json.loads(path.read_text())
        extra = max(len(s) for r in results for s in r["planners"].values()) - 1
    except (ValueError, KeyError, TypeError) as exc:
        raise ConfigError("results", f"{path}: not a zoo plan results file ({exc})") from None
    check_output_path(path.parent / "plan_report.md", "results")
    old_path = path.parent / "plan_report.json"
    old = json.loads(old_path.read_text()) if old_path.is_file() else {}
    summary = {**old, **summarise(results, extra, float(old.get("differ_deg", 45.0)))}
    header = (f"# Affordance-VP view planning: {len(results)} scenes, affordance={summary.get('affordance')}, "
              f"scorer={summary.get('scorer')}, fusion={summary.get('fusion')}" + (f", ckpt={summary['ckpt']}" if summary.get("ckpt") else ""))
    old_path.write_text(json.dumps(summary, indent=1))
    (path.parent / "plan_report.md").write_text(markdown_report(summary, header))
    write_csvs(path.parent, summary)
    _print(summary, results, True, Console(stderr=True))
    print(f"report rebuilt in {path.parent}")
    return 0


def write_csvs(run_dir: Path, summary: dict) -> None:
    """``plan_table.csv`` and ``plan_sign_tests.csv`` (:func:`zoo.tog.plan_pipeline.summary_rows`) in ``run_dir``."""
    import csv

    from zoo.tog.plan_pipeline import summary_rows  # local: light entry point

    for name, rows in zip(("plan_table.csv", "plan_sign_tests.csv"), summary_rows(summary)):
        if not rows:
            continue
        with open(run_dir / name, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            for r in rows:
                w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else ("" if v is None else v)) for k, v in r.items()})


def _print(summary: dict, results: list[dict], report: bool, console) -> None:
    from rich.console import Console
    from rich.table import Table

    out = Console()
    if report:
        row = summary["pairs"]["overall"]
        table = Table(title=f"TOG success after k extra views ({summary['scenes']} scenes)")
        table.add_column("planner")
        ks = range(summary["extra_views"] + 1)
        for k in ks:
            table.add_column(f"@{k}", justify="right")
        for p in summary["planners"]:
            table.add_row(p, *[("" if row.get(f"{p}@{k}") is None else f"{row[f'{p}@{k}']:.2f}") for k in ks])
        out.print(table)
        return
    table = Table(title="Affordance-VP")
    for col in ("scene", "grasp", "score", "success per view", "preprocess ms", "inference ms", "planning ms"):
        table.add_column(col, justify="left" if col == "scene" else "right")
    for r in results:
        steps = r["planners"]["affordance_vp"]
        last = steps[-1]
        lat = {k: 1000 * sum(s["latency"][k] for s in steps) / len(steps) for k in ("preprocess", "inference", "planning")}
        table.add_row(r["scene"]["id"], str(last["top"]), "" if last["top_score"] is None else f"{last['top_score']:.3f}",
                      " -> ".join(str(int(s["success"])) for s in steps), f"{lat['preprocess']:.1f}", f"{lat['inference']:.1f}",
                      f"{lat['planning']:.1f}")
    out.print(table)


VERB = Verb(
    name="plan",
    help="affordance-guided view planning (Affordance-VP) on occluded TOG scenes",
    run=run,
    usage="zoo plan [report] [ckpt=PATH] [--cfg job] [KEY=VALUE ...]",
    config="plan",
    subverbs={"report": "run every planner of pipeline.planners and write plan_report.md/json and PNGs "
                        "(the same as report=true; results=RUN/plan_results.json rebuilds a run's report)"},
    examples=("zoo plan ckpt=checkpoints/tog_v2/RUN/checkpoints/last.ckpt",
              "zoo plan report pipeline.affordance=oracle pipeline.scorer=oracle",
              "zoo plan report results=checkpoints/plan-report/RUN/plan_results.json"),
)
