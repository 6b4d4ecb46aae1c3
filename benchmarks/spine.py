"""Platform-spine benchmark: data throughput and GG-CNN latency, measured side by side.

    python benchmarks/spine.py [--samples 200] [--out benchmarks/out/spine.json]

Measures (nothing is asserted):
- (the generator alone is measured by benchmarks/synthetic_planar_speed.py);
- samples/s of the training DataLoader (generation + inpainting + augmentation + collation)
  for 0, 1 and 2 worker processes;
- forward latency (ms, median of repeats) of GG-CNN and GG-CNN2 at batch 1 and 16, 300×300,
  and the training-step time per sample, so data throughput can be read against it.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from datamodules.planar import PlanarGraspDataModule  # noqa: E402
from zoo.planar import GGCNN, GGCNN2  # noqa: E402


def timed(fn, repeats: int) -> list[float]:
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return out


def bench_loader(n: int, workers: int) -> float:
    dm = PlanarGraspDataModule(n_train=n, batch_size=8, num_workers=workers)
    loader = dm.train_dataloader()
    it = iter(loader)
    next(it)  # start-up (worker spawn) excluded
    t = time.perf_counter()
    count = 0
    for batch in it:
        count += batch["image"].shape[0]
    return count / (time.perf_counter() - t)


@torch.no_grad()
def bench_forward(model, batch: int, repeats: int) -> float:
    model.eval()
    x = torch.rand(batch, 1, 300, 300) * 0.1 + 0.6
    model(x)
    return statistics.median(timed(lambda: model(x), repeats)) * 1000


def bench_train_step(model, batch: int, repeats: int) -> float:
    model.train()
    opt = torch.optim.Adam(model.parameters(), 1e-3)
    x = torch.rand(batch, 1, 300, 300) * 0.1 + 0.6
    g = torch.tensor([[[150.0, 150.0, 0.3, 60.0, 30.0]]]).expand(batch, 1, 5).contiguous()

    def step():
        loss = model.compute_loss(model(x), g)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()

    step()
    return statistics.median(timed(step, repeats)) * 1000 / batch


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=10)
    ap.add_argument("--out", default="benchmarks/out/spine.json")
    args = ap.parse_args()
    res: dict = {
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "torch": torch.__version__,
                    "threads": torch.get_num_threads()},
        "command": "python benchmarks/spine.py " + " ".join(sys.argv[1:]),
    }
    res["loader_samples_per_s"] = {str(w): bench_loader(args.samples, w) for w in (0, 1, 2)}
    res["forward_ms"] = {}
    res["train_ms_per_sample"] = {}
    for name, cls in (("ggcnn", GGCNN), ("ggcnn2", GGCNN2)):
        m = cls()
        res["forward_ms"][name] = {str(b): bench_forward(m, b, args.repeats if b == 1 else max(3, args.repeats // 3)) for b in (1, 16)}
        res["train_ms_per_sample"][name] = bench_train_step(m, 8, max(3, args.repeats // 3))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
