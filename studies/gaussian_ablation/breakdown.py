"""Why each row of a planar seed study misses, on the VALIDATION split (zoo.planar.diagnostics):
every completed trial's tested checkpoint (the best by validation) decodes its run's validation
scenes, and each image's top-1 grasp is put into one class (hit / none / angle / width / place, at
IoU 0.25 and 30 degrees); the counts are summed per row over its seeds.

Each trial's counts are also kept in its run folder (``miss_breakdown.json``, next to the tested
checkpoint's ``test_metrics.json``) and read from there when present, so a rerun computes only the
trials finished since (and the counts outlive the checkpoints).

Usage (from the repository root, PYTHONPATH=$PWD OMP_NUM_THREADS=1):
    python studies/gaussian_ablation/breakdown.py SPEC STORAGE OUT.csv [ROW ...]
e.g. python studies/gaussian_ablation/breakdown.py sweeps/gaussian_ablation_seeds.yaml \
         sweeps/gaussian_ablation_seeds.journal studies/gaussian_ablation/breakdown.csv ggt ggt_smoothl1 ggcnn
"""
from __future__ import annotations

import csv
import json
import sys
import warnings
from pathlib import Path

import torch

warnings.filterwarnings("ignore")


def trial_breakdown(run: Path, ckpt: Path) -> dict:
    """The miss classes of one run's checkpoint over the run's validation scenes."""
    import zoo
    from zoo.runs import instantiate, run_config
    from zoo.planar.diagnostics import miss_breakdown

    cfg = run_config(run)
    dm = instantiate(cfg.data, "data")
    dm.setup("fit")
    model = zoo.load(ckpt).eval()
    preds, gts = [], []
    with torch.no_grad():
        for b in dm.val_dataloader():
            preds.append(model.decode(model(b["image"]), n=1)[:, 0, :5])
            gts.append(b["grasps"])
    width = max(g.shape[1] for g in gts)        # rectangles per image: NaN-padded to the widest batch
    gts = [torch.nn.functional.pad(g, (0, 0, 0, width - g.shape[1]), value=float("nan")) for g in gts]
    return miss_breakdown(torch.cat(preds), torch.cat(gts))


def main(spec_path: str, storage: str, out: str, rows: list[str]) -> None:
    from zoo.planar.diagnostics import MISS_CLASSES
    from zoo.sweep import load_spec
    from zoo.sweep.seeds import study_rows
    from zoo.sweep.storage import load_study
    from optuna.trial import TrialState

    torch.set_num_threads(1)
    spec = load_spec(spec_path, size="cpu")
    study = load_study(spec.study, storage)
    complete = [t for t in study.get_trials(deepcopy=False) if t.state == TrialState.COMPLETE]
    table = []
    for name, trials in study_rows(spec, complete):
        if rows and name not in rows:
            continue
        for t in trials:
            run = Path(t.user_attrs["run_dir"])
            ckpt = json.loads((run / "test_metrics.json").read_text())["ckpt"]
            ckpt = run / "checkpoints" / Path(ckpt).name
            kept = run / "miss_breakdown.json"
            record = json.loads(kept.read_text()) if kept.is_file() else {}
            if record.get("checkpoint") == ckpt.name:
                counts = {k: v for k, v in record.items() if k in MISS_CLASSES}
            else:
                counts = trial_breakdown(run, ckpt)
                kept.write_text(json.dumps({"checkpoint": ckpt.name, **counts}))
            row = {"row": name, "seed": t.params.get("seed"), "trial": t.number, "checkpoint": ckpt.name, **counts}
            print(json.dumps(row), flush=True)
            table.append(row)
    with open(out, "w", newline="") as f:
        w = csv.DictWriter(f, ["row", "seed", "trial", "checkpoint", *MISS_CLASSES])
        w.writeheader()
        w.writerows(table)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:])
