"""Measure the Cornell and Jacquard readers: read + augment samples/s (one core); measures only.

    .venv/bin/python benchmarks/planar_readers.py [--n 24] [--reps 3] [--image-size 300]

Writes generated copies of both datasets at their real sizes (Cornell 640 × 480 with point
clouds, Jacquard 1024 × 1024) to a temporary folder, then times ``dataset[i]`` — file reading,
inpainting, rescaling, the random rotation/scale/shift and the crop — for ``input=depth`` and
``input=rgbd``, training (augmented) and evaluation (plain crop) samples, plus Cornell's point
cloud -> depth conversion. Prints a JSON record and writes it to
``benchmarks/out/planar_readers.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
import zoo  # noqa: E402

# the Jacquard writer of the test fixtures, in the tests/ of the GraspZoo tree imported (also when
# this script runs from a copy of benchmarks/)
sys.path.insert(0, str(Path(zoo.__file__).resolve().parents[1] / "tests"))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from datamodules.planar.cornell import CornellDataset, convert_cornell  # noqa: E402
from datamodules.planar.jacquard import JACQUARD_SIZE, JacquardDataset  # noqa: E402
from datamodules.planar.synthetic import CORNELL_SIZE, SyntheticPlanarGenerator, make_cornell_dataset  # noqa: E402
from fixtures import write_jacquard_sample  # noqa: E402


def _time(ds, reps: int) -> dict:
    ds[0]  # warm-up
    per = []
    t0 = time.perf_counter()
    for _ in range(reps):
        for i in range(len(ds)):
            t = time.perf_counter()
            ds[i]
            per.append(time.perf_counter() - t)
    total = time.perf_counter() - t0
    return {"samples_per_s": len(per) / total, "ms_per_sample_median": float(np.median(per) * 1e3),
            "ms_per_sample_p95": float(np.percentile(per, 95) * 1e3), "samples": len(per)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=24, help="images written per dataset")
    ap.add_argument("--reps", type=int, default=3, help="passes over the images per measurement")
    ap.add_argument("--image-size", type=int, default=300, help="network input side (data.image_size)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "planar_readers.json")
    args = ap.parse_args()

    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    warnings.simplefilter("ignore")
    rec: dict = {"benchmark": "planar_readers", "n_images": args.n, "reps": args.reps, "image_size": args.image_size,
                 "cornell_size_hw": list(CORNELL_SIZE), "jacquard_size_hw": [JACQUARD_SIZE, JACQUARD_SIZE], "results": {}}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t = time.perf_counter()
        make_cornell_dataset(tmp / "cornell", args.n, SyntheticPlanarGenerator(size=CORNELL_SIZE, seed=0), progress=False)
        rec["cornell_write_s"] = time.perf_counter() - t
        t = time.perf_counter()
        conv = convert_cornell(tmp / "cornell", force=True, progress=False)
        dt = time.perf_counter() - t
        rec["cornell_convert"] = {"files": conv["converted"], "files_per_s": conv["converted"] / dt,
                                  "ms_per_file": dt / max(conv["converted"], 1) * 1e3}

        gen = SyntheticPlanarGenerator(size=(JACQUARD_SIZE, JACQUARD_SIZE), seed=0)
        t = time.perf_counter()
        for i in range(args.n):
            s = gen.sample(i)
            depth = np.where(s["depth"] > 0, s["depth"], float(np.median(s["depth"]))).astype(np.float32)
            write_jacquard_sample(tmp / "jacquard", f"object{i // 4:03d}", i % 4, depth, s["rgb"], s["grasps"])
        rec["jacquard_write_s"] = time.perf_counter() - t

        for name, cls in (("cornell", CornellDataset), ("jacquard", JacquardDataset)):
            root = tmp / name
            t = time.perf_counter()
            cls(root)
            rec["results"][f"{name}/index_s"] = time.perf_counter() - t
            for inp in ("depth", "rgbd"):
                for train in (True, False):
                    ds = cls(root, image_size=args.image_size, input=inp, train=train)
                    key = f"{name}/{inp}/{'train_augmented' if train else 'eval_crop'}"
                    rec["results"][key] = _time(ds, args.reps)
                    print(f"{key:36s} {rec['results'][key]['samples_per_s']:8.1f} samples/s", file=sys.stderr)
    rec.update(python=platform.python_version(), numpy=np.__version__, opencv=cv2.__version__,
               torch=torch.__version__, cpu=platform.processor() or platform.machine(), cpus=os.cpu_count(),
               threads="cv2 1, torch 1")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rec, indent=2) + "\n")
    print(json.dumps(rec, indent=2))


if __name__ == "__main__":
    main()
