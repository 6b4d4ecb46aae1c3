"""Writes the checkpoints of ``tests/test_legacy_checkpoints.py`` and the outputs they must give.

These files were made by GraspZoo at commit ``db13dcb`` (the last one whose checkpoints hold the
hyper-parameters flat: ``sigma_q``, ``nms_window``, ``affordance_weight``, ... at the top level of
``hyper_parameters``), with

    PYTHONPATH=. python tests/data/legacy/make_legacy_checkpoints.py

and are committed so that later versions are tested against them: every later version must load
them with ``zoo.load`` and give the recorded outputs. Re-running this script with a later version
writes checkpoints of *that* version, which is not what the test is for; leave the files alone.

Each model is small (narrow channels), has non-default values in every hyper-parameter group
(target encoding, loss, decoding, affordance) so that a wrong translation of an old key shows in
the outputs, and is saved the way training saves it (Lightning's ``Trainer.save_checkpoint``,
no optimiser step). ``<name>.npz`` holds the inputs and the outputs recorded at creation time.
"""
from __future__ import annotations

from pathlib import Path

import lightning as L
import numpy as np
import torch

HERE = Path(__file__).resolve().parent


def save(model, name: str) -> None:
    trainer = L.Trainer(max_steps=0, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                        enable_model_summary=False)
    trainer.strategy.connect(model)
    trainer.save_checkpoint(HERE / f"{name}.ckpt", weights_only=True)


def planar_rects(seed: int) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    g = torch.rand(2, 3, 5, generator=gen)
    g[..., 0:2] = 16 + 32 * g[..., 0:2]          # centres in a 64×64 image
    g[..., 2] = (g[..., 2] - 0.5) * np.pi
    g[..., 3] = 10 + 20 * g[..., 3]              # opening
    g[..., 4] = 4 + 6 * g[..., 4]                # jaw
    g[1, 2] = float("nan")                       # a padding row
    return g


def planar(model, name: str, channels: int) -> None:
    torch.manual_seed(1)
    for p in model.parameters():                 # not the init's zeros (DCN offsets): every weight matters
        p.data.add_(0.05 * torch.randn_like(p))
    model.eval()
    x = torch.rand(2, channels, 64, 64, generator=torch.Generator().manual_seed(2)) * 0.3 + 0.5
    with torch.no_grad():                        # quality about 0.5: rectangles above the threshold to compare
        shift = 0.5 - float(model(x)["quality"].mean())
        for key, p in model.named_parameters():
            if key.endswith("quality.bias"):
                p.data.add_(shift)
    grasps = planar_rects(3)
    with torch.no_grad():
        outputs = model(x)
        losses = model.compute_loss(outputs, grasps)
        rows = model.decode({k: v for k, v in outputs.items() if "/" not in k}, n=5)
    save(model, name)
    np.savez_compressed(HERE / f"{name}.npz", image=x.numpy(), grasps=grasps.numpy(), rows=rows.numpy(),
             loss=np.array([float(losses["loss"])]),
             **{"map_" + k.replace("/", "_"): v.numpy() for k, v in outputs.items()})


def tog_v2() -> None:
    import sys

    sys.path.insert(0, str(HERE.parent.parent))
    from tests.test_tog_models import CLASSES, TASKS, TINY_V2, make_batch
    from zoo.tog import TOGv2

    torch.manual_seed(4)
    model = TOGv2(**TINY_V2, affordance_weight=0.7, affordance_sigma=0.02, rep_alpha=0.3, pos_weight=2.0, lr=2e-3)
    model._set_vocab(TASKS, CLASSES, source="the script")
    model.eval()
    batch = make_batch(b=2, seed=5)
    with torch.no_grad():
        losses = model.compute_loss(model(batch), batch)
    pts, grasps = batch["points"][0], batch["grasps"][0]
    scores = model.score(pts, "stab", grasps, object_class="mug")
    affordance = model.affordance(pts.numpy(), "cut", object_class="knife")
    save(model, "tog_v2")
    np.savez_compressed(HERE / "tog_v2.npz", points=pts.numpy(), grasps=grasps.numpy(), scores=np.asarray(scores),
             affordance=np.asarray(affordance), batch_seed=np.array([5]),
             **{"loss_" + k: np.array([float(v)]) for k, v in losses.items()})


def main() -> None:
    from zoo.planar import GGCNN, GaussianGCNN

    torch.manual_seed(0)
    planar(GaussianGCNN(channels=4, sigma_q=0.1, sigma_a=1.5, sigma_jaw=2.0, angle_bins=12,
                        scale_weights=[1.0, 0.3, 0.2], head_weights=[1.0, 2.0, 0.5], angle_readout="argmax",
                        band=0.4, max_width=80.0, quality_sigma=1.0, angle_sigma=1.5, width_sigma=0.5,
                        nms_window=9, quality_threshold=0.05, jaw_ratio=0.4, lr=2e-3), "gaussian_gcnn_ggt", 1)
    torch.manual_seed(0)
    planar(GGCNN(band=0.5, max_width=60.0, quality_sigma=1.5, angle_sigma=1.0, width_sigma=0.0, nms_window=11,
                 quality_threshold=0.01, jaw_ratio=0.6, weight_decay=1e-5), "ggcnn", 1)
    tog_v2()


if __name__ == "__main__":
    main()
