"""Measure the synthetic planar scene generator's speed (samples/s, one core); measures only.

    .venv/bin/python benchmarks/synthetic_planar_speed.py [--n 300] [--size 300] [--cornell 3]

Prints a JSON record and writes it to ``benchmarks/out/synthetic_planar_speed.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from datamodules.planar.synthetic import CORNELL_SIZE, SyntheticPlanarGenerator, write_cornell_sample  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=300, help="samples to time")
    ap.add_argument("--size", type=int, default=300, help="square image side, pixels")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cornell", type=int, default=3, help="Cornell-format (640x480) samples to write and time; 0: skip")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "synthetic_planar_speed.json")
    args = ap.parse_args()

    cv2.setNumThreads(1)  # one core
    gen = SyntheticPlanarGenerator(size=(args.size, args.size), seed=args.seed)
    for i in range(5):  # warm-up (imports, allocator)
        gen.sample(10**6 + i)
    per = np.empty(args.n)
    grasps = 0
    t0 = time.perf_counter()
    for i in range(args.n):
        t = time.perf_counter()
        s = gen.sample(i)
        per[i] = time.perf_counter() - t
        grasps += len(s["grasps"])
    total = time.perf_counter() - t0
    rec = {
        "benchmark": "synthetic_planar_speed",
        "size_hw": [args.size, args.size],
        "n": args.n,
        "seed": args.seed,
        "samples_per_s": args.n / total,
        "ms_per_sample_median": float(np.median(per) * 1e3),
        "ms_per_sample_p95": float(np.percentile(per, 95) * 1e3),
        "grasps_per_sample": grasps / max(args.n, 1),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "cv2_threads": cv2.getNumThreads(),
    }
    if args.cornell > 0:
        cg = SyntheticPlanarGenerator(size=CORNELL_SIZE, seed=args.seed)
        with tempfile.TemporaryDirectory() as tmp:
            t_gen = t_write = 0.0
            for i in range(args.cornell):
                t = time.perf_counter()
                s = cg.sample(i)
                t_gen += time.perf_counter() - t
                t = time.perf_counter()
                write_cornell_sample(tmp, 100 + i, s, cg.camera)
                t_write += time.perf_counter() - t
        rec["cornell_640x480"] = {
            "n": args.cornell,
            "generate_ms_per_sample": t_gen / args.cornell * 1e3,
            "write_ms_per_sample": t_write / args.cornell * 1e3,
        }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(rec, indent=2) + "\n")
    print(json.dumps(rec, indent=2))


if __name__ == "__main__":
    main()
