"""Planar-model latency, measured side by side: GG-CNN, GR-ConvNet and every Gaussian-GCNN variant.

    .venv/bin/python benchmarks/planar_latency.py [--size 224] [--repeats 5] [--devices cpu,cuda]

For each model, on the CPU and (when present) on CUDA, at batch 1 and 16 (nothing is asserted):

- ``forward``: the network alone on a ready ``(B, 1, S, S)`` depth tensor (normalisation included);
  Gaussian-GCNN runs its full-resolution heads only, as at inference;
- ``pipeline``: what ``predict_grasps`` does, batched — preprocessing (depth inpainting of each
  image, padding to the model's size multiple), the forward pass and decoding (smoothing,
  max-pool NMS, angle and width read-out, top 5 rectangles) until the rectangles are on the CPU.

Inputs are synthetic scenes (with missing-depth holes, so inpainting does real work). Times are
the minimum (``*_ms``, the figure least disturbed by other load on a shared machine; medians as
``*_ms_median``) over ``--repeats`` runs (a third of them, at least 2, at batch 16 on the CPU)
after one warm-up, in ms per batch and per image; each repeat runs every model in turn, so that
load from elsewhere falls on all of them alike. Writes ``benchmarks/out/planar_latency.json`` and a bar chart
``benchmarks/out/planar_latency.png`` (drawn with OpenCV), and records each model's ratio to
GR-ConvNet on the same device. Li et al. (2022) report 9-10 ms per image on an RTX 2080Ti.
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

from datamodules.synthetic_planar import SyntheticPlanarGenerator  # noqa: E402
from zoo.planar import GGCNN, GaussianGCNN, GRConvNet  # noqa: E402
from zoo.planar.gaussian_gcnn import ABLATIONS  # noqa: E402

BATCHES = (1, 16)


def build_models() -> dict:
    models = {"ggcnn": GGCNN(), "grconvnet": GRConvNet()}
    for name, flags in ABLATIONS.items():
        models[f"gaussian_gcnn:{name}"] = GaussianGCNN(**flags)
    return {k: m.eval() for k, m in models.items()}


def network(model, x):
    return model(x, all_scales=False) if isinstance(model, GaussianGCNN) else model(x)


def pipeline(model, depths: list[np.ndarray], device) -> np.ndarray:
    """Depth images -> top-5 rectangles per image, as ``predict_grasps`` does, for a batch."""
    h, w = depths[0].shape
    out = {k: v[..., :h, :w] for k, v in network(model, prepared_input(model, depths, device)).items()}
    return model.decode(out, n=5).cpu().numpy()


def prepared_input(model, depths: list[np.ndarray], device) -> torch.Tensor:
    x = torch.cat([model.image_tensor(d) for d in depths]).to(device)
    m = model.size_multiple
    return F.pad(x, (0, (-x.shape[-1]) % m, 0, (-x.shape[-2]) % m), mode="replicate")


@torch.no_grad()
def bench_device(models: dict, depths: list[np.ndarray], device: str, repeats: int) -> dict:
    """Minimum (and median) ms of every model; the repeats go round the models in turn, so a
    burst of load from elsewhere on a shared machine hits them all alike."""
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    for model in models.values():
        model.to(device)
    res = {name: {"parameters": sum(p.numel() for p in m.parameters())} for name, m in models.items()}
    for b in BATCHES:
        reps = repeats if (b == 1 or device == "cuda") else max(2, repeats // 3)
        batch = depths[:b]
        inputs = {name: prepared_input(m, batch, device) for name, m in models.items()}
        jobs = {
            "forward": lambda name: network(models[name], inputs[name]),
            "pipeline": lambda name: pipeline(models[name], batch, device),
        }
        for kind, job in jobs.items():
            times: dict[str, list[float]] = {name: [] for name in models}
            for name in models:  # warm-up
                job(name)
            sync()
            for _ in range(reps):
                for name in models:
                    t = time.perf_counter()
                    job(name)
                    sync()
                    times[name].append((time.perf_counter() - t) * 1000)
            for name, ts in times.items():
                row = res[name].setdefault(f"batch{b}", {"repeats": reps})
                row[f"{kind}_ms"] = min(ts)
                row[f"{kind}_ms_median"] = statistics.median(ts)
                row[f"{kind}_ms_per_image"] = min(ts) / b
    for model in models.values():
        model.cpu()
    ref = res["grconvnet"]
    for name, row in res.items():
        row["ratio_to_grconvnet"] = {
            f"batch{b}": {k: row[f"batch{b}"][k] / ref[f"batch{b}"][k]
                          for k in ("forward_ms", "pipeline_ms", "forward_ms_median", "pipeline_ms_median")}
            for b in BATCHES
        }
        print(f"{device:5s} {name:24s} " + "  ".join(
            f"b{b}: fwd {row[f'batch{b}']['forward_ms_per_image']:7.1f} pipe {row[f'batch{b}']['pipeline_ms_per_image']:7.1f} ms/img"
            for b in BATCHES) + f"  fwd b1 / GR-ConvNet {row['ratio_to_grconvnet']['batch1']['forward_ms']:.2f}", flush=True)
    return res


def draw_chart(results: dict, size: int, path: Path) -> None:
    """Grouped bars (ms per image) per device: forward / pipeline at batch 1 and 16."""
    series = [("batch1", "forward_ms_per_image", "fwd b1", (180, 119, 31)),
              ("batch1", "pipeline_ms_per_image", "pipeline b1", (232, 199, 174)),
              ("batch16", "forward_ms_per_image", "fwd b16 /img", (14, 127, 255)),
              ("batch16", "pipeline_ms_per_image", "pipeline b16 /img", (120, 187, 255))]
    panel_h, left, right, top, bottom = 380, 70, 20, 50, 90
    names = list(next(iter(results.values())))
    group_w = 120
    width = left + right + group_w * len(names)
    img = np.full((panel_h * len(results), width, 3), 255, np.uint8)
    font = cv2.FONT_HERSHEY_SIMPLEX
    for p, (device, res) in enumerate(results.items()):
        y0 = p * panel_h
        vmax = max(res[n][b][k] for n in names for b, k, _, _ in series) * 1.1
        plot_h = panel_h - top - bottom
        base = y0 + top + plot_h
        cv2.putText(img, f"{device}: ms per image (min of repeats), {size}x{size} depth, lower is better", (left, y0 + 25), font, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
        cv2.line(img, (left, base), (width - right, base), (0, 0, 0), 1)
        cv2.line(img, (left, y0 + top), (left, base), (0, 0, 0), 1)
        mag = 10 ** np.floor(np.log10(vmax / 4))
        step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= vmax / 5)
        for t in np.arange(0, vmax, step):
            y = int(base - t / vmax * plot_h)
            cv2.line(img, (left - 4, y), (left, y), (0, 0, 0), 1)
            cv2.putText(img, f"{t:g}", (5, y + 4), font, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        bar_w = (group_w - 20) // len(series)
        for i, name in enumerate(names):
            gx = left + 10 + i * group_w
            for j, (b, k, _, colour) in enumerate(series):
                v = res[name][b][k]
                x = gx + j * bar_w
                cv2.rectangle(img, (x, int(base - v / vmax * plot_h)), (x + bar_w - 2, base), colour, -1)
            label = name.replace("gaussian_gcnn:", "G-GCNN ")
            for li, part in enumerate(label.split(" ")):
                cv2.putText(img, part, (gx, base + 18 + 16 * li), font, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
            ratio = res[name]["ratio_to_grconvnet"]["batch1"]["forward_ms"]
            cv2.putText(img, f"x{ratio:.2f}", (gx, base + 52), font, 0.4, (90, 90, 90), 1, cv2.LINE_AA)
        lx = left
        for _, _, label, colour in series:
            cv2.rectangle(img, (lx, y0 + panel_h - 22), (lx + 14, y0 + panel_h - 8), colour, -1)
            cv2.putText(img, label, (lx + 18, y0 + panel_h - 10), font, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
            lx += 40 + 9 * len(label)
        cv2.putText(img, "xN = forward b1 time / GR-ConvNet's", (lx + 10, y0 + panel_h - 10), font, 0.42, (90, 90, 90), 1, cv2.LINE_AA)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), img):
        raise OSError(f"could not write {path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=224, help="square input side, pixels (224: the paper's)")
    ap.add_argument("--repeats", type=int, default=5, help="timed runs per measurement (a third at CPU batch 16)")
    ap.add_argument("--devices", default="cpu,cuda", help="comma-separated; cuda is skipped when absent")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "planar_latency.json")
    args = ap.parse_args()
    torch.manual_seed(0)
    gen = SyntheticPlanarGenerator(size=(args.size, args.size), seed=0)
    depths = [gen.sample(i)["depth"] for i in range(max(BATCHES))]
    models = build_models()
    devices = [d for d in args.devices.split(",") if d == "cpu" or (d == "cuda" and torch.cuda.is_available())]
    record = {
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "torch": torch.__version__,
                    "threads": torch.get_num_threads(),
                    "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None},
        "command": " ".join(["python benchmarks/planar_latency.py", *sys.argv[1:]]),
        "input": f"{args.size}x{args.size} depth",
        "paper": "Li et al. (2022): 9-10 ms per image on an RTX 2080Ti",
        "results": {},
    }
    for device in devices:
        record["results"][device] = bench_device(models, depths, device, args.repeats)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=2) + "\n")
    draw_chart(record["results"], args.size, args.out.with_suffix(".png"))
    print(f"wrote {args.out} and {args.out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
