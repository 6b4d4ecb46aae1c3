"""Time the GOOD descriptor (zoo/ortho/good.py) per cloud: 1k, 10k and 100k points at 15 and 150 bins.

    .venv/bin/python benchmarks/good_descriptor.py [--reps 20] [--clouds 5]

Clouds are surface samples of the synthetic restaurant objects (datamodules/objects/), one per
class for ``--clouds`` classes; each (points, bins) cell is timed over ``--reps`` repetitions per
cloud after a warm-up call and reported as median and mean milliseconds per cloud. The orthographic
depth views (``orthographic_views(kind="depth")``) are timed at the same sizes. Prints a JSON
record and writes it to ``benchmarks/out/good_descriptor.json``.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from datamodules.objects import OBJECT_CLASSES, SyntheticObjectDataset  # noqa: E402
from zoo.ortho import good_descriptor, orthographic_views  # noqa: E402


def _time(fn, clouds, reps: int) -> dict:
    for c in clouds:
        fn(c)                                   # warm-up
    per = []
    for c in clouds:
        for _ in range(reps):
            t = time.perf_counter()
            fn(c)
            per.append(time.perf_counter() - t)
    per = np.asarray(per) * 1e3
    return {"median_ms": round(float(np.median(per)), 4), "mean_ms": round(float(per.mean()), 4),
            "min_ms": round(float(per.min()), 4), "calls": len(per)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--clouds", type=int, default=5)
    args = ap.parse_args()
    rows = []
    for n in (1_000, 10_000, 100_000):
        ds = SyntheticObjectDataset(n_per_class=1, n_points=n, seed=0, classes=list(OBJECT_CLASSES[: args.clouds]))
        clouds = [ds[i]["points"].astype(np.float64) for i in range(len(ds))]
        for bins in (15, 150):
            reps = args.reps if n < 100_000 else max(3, args.reps // 4)
            rows.append({"points": n, "bins": bins, "what": "good_descriptor",
                         **_time(lambda c: good_descriptor(c, bins=bins), clouds, reps)})
            rows.append({"points": n, "bins": bins, "what": "orthographic_views(depth)",
                         **_time(lambda c: orthographic_views(c, bins=bins, kind="depth"), clouds, reps)})
    record = {"benchmark": "good_descriptor", "python": platform.python_version(), "numpy": np.__version__,
              "machine": platform.machine(), "cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0],
              "clouds": args.clouds, "results": rows}
    out = ROOT / "benchmarks" / "out" / "good_descriptor.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=2))
    print(json.dumps(record, indent=2))


if __name__ == "__main__":
    main()
