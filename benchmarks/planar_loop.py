"""Closed-loop planar grasp prediction: ``predict_grasps`` called again and again, as on a robot.

    .venv/bin/python benchmarks/planar_loop.py [--model ggcnn] [--calls 100] [--rounds 2]

One depth image per call (a cycle of 8 synthetic scenes with missing-depth holes, at the model's
paper input size), the full pipeline: inpainting, the fast network, decoding the top 5 grasps.
Each allocator setting runs in a fresh process of its own, the two alternating ``--rounds``
times: ``glibc`` (the C library's defaults) and ``retain``
(:func:`zoo.runtime.retain_freed_memory`, as ``zoo predict`` and ``zoo simulate`` set it).
Reports the minimum and median ms per call of each process. Nothing is asserted. Writes
``benchmarks/out/planar_loop.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODES = ("glibc", "retain")


def child(model_name: str, mode: str, calls: int) -> dict:
    sys.path.insert(0, str(ROOT))
    import torch

    from datamodules.planar.synthetic import SyntheticPlanarGenerator
    from zoo.planar import GGCNN, GGCNN2, GaussianGCNN, GRConvNet
    from zoo.planar.fast import retain_freed_memory

    retained = retain_freed_memory() if mode == "retain" else False
    torch.manual_seed(0)
    cls = {"ggcnn": GGCNN, "ggcnn2": GGCNN2, "grconvnet": GRConvNet, "gaussian_gcnn": GaussianGCNN}[model_name]
    model = cls().eval()
    side = 300 if model_name in ("ggcnn", "ggcnn2") else 224
    gen = SyntheticPlanarGenerator(size=(side, side), seed=0)
    depths = [gen.sample(i)["depth"] for i in range(8)]
    for i in range(5):
        model.predict_grasps(depths[i % 8], n=5)
    times = []
    for i in range(calls):
        t = time.perf_counter()
        model.predict_grasps(depths[i % 8], n=5)
        times.append((time.perf_counter() - t) * 1000)
    return {"mode": mode, "retained": retained, "min_ms": min(times), "median_ms": statistics.median(times),
            "threads": torch.get_num_threads()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="ggcnn", choices=("ggcnn", "ggcnn2", "grconvnet", "gaussian_gcnn"))
    ap.add_argument("--calls", type=int, default=100)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--child", choices=MODES, help=argparse.SUPPRESS)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "planar_loop.json")
    args = ap.parse_args()
    if args.child:
        print(json.dumps(child(args.model, args.child, args.calls)))
        return
    runs = []
    for r in range(args.rounds):
        for mode in MODES:
            out = subprocess.run([sys.executable, __file__, "--child", mode, "--model", args.model,
                                  "--calls", str(args.calls)], capture_output=True, text=True, check=True)
            rec = json.loads(out.stdout.strip().splitlines()[-1]) | {"round": r}
            runs.append(rec)
            print(f"round {r} {mode:6s} min {rec['min_ms']:6.2f} ms  median {rec['median_ms']:6.2f} ms per call", flush=True)
    summary = {m: {"min_ms": min(x["min_ms"] for x in runs if x["mode"] == m),
                   "median_of_medians_ms": statistics.median(x["median_ms"] for x in runs if x["mode"] == m)}
               for m in MODES}
    record = {"command": " ".join(["python benchmarks/planar_loop.py", *sys.argv[1:]]), "model": args.model,
              "calls_per_process": args.calls, "cpus": os.cpu_count(), "runs": runs, "summary": summary}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=2) + "\n")
    for m, s in summary.items():
        print(f"{m:6s}: best {s['min_ms']:.2f} ms, median {s['median_of_medians_ms']:.2f} ms per call")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
