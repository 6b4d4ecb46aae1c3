"""The simulated-success table of a planar study's report (a ``zoo sweep report`` plug-in that extends
the planar one; registered by name in :data:`zoo.registry.REPORTS`, see :mod:`zoo.sweep.plugins`).

When ``sim/false_positives.csv`` is in the report's folder (written by ``zoo simulate
mode=false_positives false_positives.runs_dir=<the study's runs> false_positives.checkpoint=tested
run_dir=<report folder>/sim``: each trial's tested checkpoint on the synthetic shapes in PyBullet,
:mod:`zoo.sim.false_positives`), the planar sections get, per row and over its seeds, mean ± sd of the
rectangle accuracy there, the simulated success, the geometric pass rate and the false-positive rates
(rectangle-correct grasps that fail in simulation / the geometric check), rows joined to trials by run
folder (:func:`sim_section`).
"""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

__all__ = ["THREAD", "EXTENDS", "SIM_CSV", "SIM_COLUMNS", "supplement", "sim_section"]

THREAD = "sim"
EXTENDS = "planar"
SIM_CSV = Path("sim") / "false_positives.csv"
#: (header, false_positives.csv column) of the simulated-success table
SIM_COLUMNS = (("rectangle acc.", "rect_accuracy"), ("sim. success", "sim_rate"), ("geometric pass", "geometric_rate"),
               ("FP: sim. fail", "fp_sim_rate"), ("FP: geometry fail", "fp_geo_rate"))


def supplement(rows, out_dir) -> list[str]:
    """The table of the report folder's :data:`SIM_CSV` (``[]`` without one)."""
    return sim_section(rows, Path(out_dir) / SIM_CSV)


def sim_section(rows, path: Path) -> list[str]:
    """The simulated-success table of the rows (``[(name, trials)]``) from a ``false_positives.csv``
    of their checkpoints (see the module docstring); ``[]`` when the file is missing."""
    path = Path(path)
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        read = [r for r in csv.DictReader(f) if r.get("run_dir")]
    # joined by run folder: its resolved path, else its last two parts (<study>/trial-NNNN), so a
    # file written from another working directory, or a study's records moved elsewhere, still join
    measured = {str(Path(r["run_dir"]).resolve()): r for r in read}
    by_tail = {Path(r["run_dir"]).parts[-2:]: r for r in read}

    def lookup(t):
        run = t.user_attrs.get("run_dir")
        if not run:
            return None
        return measured.get(str(Path(run).resolve())) or by_tail.get(Path(run).parts[-2:])

    lines = ["## Simulated grasp success", "",
             f"Each trial's tested checkpoint on single synthetic shapes in PyBullet (`{path.name}`; "
             "`zoo simulate mode=false_positives`): top-1 grasp judged by the rectangle metric against the object's "
             "projected ground truth, executed, and checked against the analytic shape. Mean ± sd over seeds, in %; "
             "FP = rectangle-correct grasps that fail (in simulation / the geometric check) over rectangle-correct "
             "grasps; counts summed over seeds.", "",
             "| configuration | seeds | scenes | " + " | ".join(h for h, _ in SIM_COLUMNS) + " | rect. correct → sim. fail |",
             "|---|---:|---:|" + "---:|" * len(SIM_COLUMNS) + "---:|"]
    found = 0
    for k, ts in rows:
        got = [r for r in map(lookup, ts) if r is not None]
        if not got:
            continue
        found += len(got)
        cells = []
        for _, col in SIM_COLUMNS:
            vals = [float(r[col]) for r in got if r.get(col) not in (None, "", "nan")]
            vals = [v for v in vals if math.isfinite(v)]
            if not vals:
                cells.append("n/a")
                continue
            sd = f" ± {100 * float(np.std(vals, ddof=1)):.1f}" if len(vals) > 1 else ""
            cells.append(f"{100 * float(np.mean(vals)):.1f}{sd}")
        scenes = sum(int(float(r.get("evaluated") or 0)) for r in got)
        fails = sum(int(float(r.get("rect_correct_sim_fail") or 0)) for r in got)
        correct = sum(int(float(r.get("rect_correct") or 0)) for r in got)
        lines.append(f"| {k} | {len(got)} | {scenes} | " + " | ".join(cells) + f" | {fails}/{correct} |")
    if not found:
        return lines[:2] + [f"`{path}` holds none of this study's trials (joined by run folder).", ""]
    return lines + [""]
