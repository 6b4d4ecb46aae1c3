"""How much of a checkpoint's validation accuracy is its batch-norm statistics: validate a run's
``checkpoints/last.ckpt`` (its run config's validation split, top-1 grasp, IoU 0.25 / 30 degrees) with
the statistics it stores, then twice with the statistics re-estimated over the training split
(cumulative average over ``BATCHES`` training batches, two different training passes).

Usage (from the repository root, PYTHONPATH=$PWD OMP_NUM_THREADS=1):
    python studies/gaussian_ablation/stability_probe.py RUN_DIR [BATCHES]
"""
from __future__ import annotations

import sys
import warnings

import torch

warnings.filterwarnings("ignore")


def main(run: str, batches: int = 100) -> None:
    import zoo
    from zoo.runs import instantiate, run_config
    from zoo.geometry.iou import rect_match_batch

    torch.set_num_threads(1)
    dm = instantiate(run_config(run).data, "data")
    dm.setup("fit")
    val = list(dm.val_dataloader())
    model = zoo.load(f"{run}/checkpoints/last.ckpt")
    layers = [m for m in model.modules() if isinstance(m, torch.nn.modules.batchnorm._BatchNorm)]

    def accuracy() -> float:
        model.eval()
        with torch.no_grad():
            hits = sum(int(rect_match_batch(model.decode(model(b["image"]), n=1)[:, 0, :5], b["grasps"]).sum()) for b in val)
        return hits / sum(len(b["image"]) for b in val)

    print(f"stored statistics: {accuracy():.3f}")
    for rep in range(2):
        torch.manual_seed(100 + rep)                # the training pass's order and augmentation
        for m in layers:
            m.reset_running_stats()
            m.momentum = None
            m.train()
        with torch.no_grad():
            for i, b in enumerate(dm.train_dataloader()):
                if i >= batches:
                    break
                model(b["image"])
        print(f"re-estimated over {batches} training batches, pass {rep}: {accuracy():.3f}")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 100)
