"""Planar-model latency and FLOP efficiency, fast inference path vs training path, side by side.

    .venv/bin/python benchmarks/planar_latency.py [--quick] [--repeats 10] [--devices cpu,cuda] [--threads N]
                                                  [--allocator retain|glibc]

Models: GG-CNN and GG-CNN2 at 300×300, GR-ConvNet and every Gaussian-GCNN ablation row at
224×224 (their papers' input sizes; ``--size`` forces one side for all). For each model, device,
batch 1 and 16 and both paths (nothing is asserted):

- ``forward``: the network alone on a ready ``(B, 1, S, S)`` depth tensor (normalisation
  included). ``fast``: :meth:`~zoo.planar.module.PlanarGraspModule.to_inference` (phase
  convolutions, folded BN and heads, channels-last); ``train``: the training network in eval
  mode (Gaussian-GCNN with its full-resolution heads only, as at inference);
- ``pipeline``: depth images (numpy, with missing-depth holes) to the top-5 rectangles on the
  CPU - preprocessing (inpainting, padding), forward and decoding. ``fast``:
  ``predict_grasps`` on the list of images (fast network, peak-only smoothing of angle/width,
  doubling max-pool NMS); ``train``: the same preprocessing, the training network and the
  previous decoder (every map smoothed whole, ``max_pool2d`` NMS), i.e. GraspZoo's pipeline
  before the fast path.

FLOPs per image are counted with ``torch.utils.flop_counter.FlopCounterMode`` (2 per
multiply-add); torchvision's deformable convolution, which it does not know, is counted as the
convolution it generalises (``2·B·Cout·Ho·Wo·Cin·kh·kw``, the bilinear sampling not counted).
``gflops_per_s`` = counted FLOPs / forward time; the ceiling is a 2048² float32 matmul measured
in the same run (before and after the models; the better figure is used). Because a shared
machine's speed drifts over minutes, the fast path's batch-16 forward is also measured side by
side: a short matmul timing right before each timed call, each call's GFLOP/s divided by it
(``fraction_of_ceiling_beside``, the best round; its median too). The ≥ 50% target is judged on
that ratio; the run-wide ratio is printed beside it. ``floor_ms`` = FLOPs / ceiling, the time the FLOPs would take
at matmul speed.

Times are the minimum (``*_ms``; medians as ``*_ms_median``) over the repeats after one warm-up;
each repeat goes round all models in turn so that load from elsewhere on a shared machine falls on
all alike, and the load average is recorded. Each timed call follows an untimed call of the same
model and path: the steady state of a model called in a loop, as on a robot, rather than a call
whose buffers the previous model's calls have just evicted from the caches. The process keeps
freed memory for reuse (:func:`zoo.planar.fast.retain_freed_memory`, as ``zoo predict`` and
``zoo simulate`` do); ``--allocator glibc`` measures the C library's defaults instead, under which
every large feature map is mapped afresh per call. Writes ``benchmarks/out/planar_latency.json`` and
``benchmarks/out/planar_latency.png`` (matplotlib), and prints the issue's targets as met / not met.
"""
from __future__ import annotations

import argparse
import json
import math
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
from torch.utils.flop_counter import FlopCounterMode  # noqa: E402

from datamodules.planar.synthetic import SyntheticPlanarGenerator  # noqa: E402
from zoo.planar import GGCNN, GGCNN2, GaussianGCNN, GRConvNet  # noqa: E402
from zoo.planar.fast import retain_freed_memory  # noqa: E402
from zoo.planar.gaussian_gcnn import ABLATIONS  # noqa: E402

BATCHES = (1, 16)
PATHS = ("fast", "train")


def build_models() -> dict:
    models = {"ggcnn": GGCNN(), "ggcnn2": GGCNN2(), "grconvnet": GRConvNet()}
    for name, flags in ABLATIONS.items():
        models[f"gaussian_gcnn:{name}"] = GaussianGCNN(**flags)
    return {k: m.eval() for k, m in models.items()}


def train_network(model, x):
    return model(x, all_scales=False) if isinstance(model, GaussianGCNN) else model(x)


# -- the pre-fast-path pipeline (reference) ---------------------------------------------------------
def _legacy_box_max(x: torch.Tensor, window: int) -> torch.Tensor:
    pad = window // 2
    y = F.max_pool2d(x[:, None], (window, 1), stride=1, padding=(pad, 0))
    return F.max_pool2d(y, (1, window), stride=1, padding=(0, pad))[:, 0]


def gaussian_blur(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """The blur of GraspZoo's decoder before the fast path: two one-channel ``conv2d`` passes."""
    if sigma <= 0:
        return x
    radius = max(1, int(math.ceil(3 * sigma)))
    t = torch.arange(-radius, radius + 1, dtype=x.dtype)
    k = torch.exp(-0.5 * (t / sigma) ** 2)
    k = k / k.sum()
    c = x.shape[1]
    mode = "reflect" if min(x.shape[-2:]) > radius else "replicate"
    y = F.conv2d(F.pad(x, (radius, radius, 0, 0), mode=mode), k.view(1, 1, 1, -1).expand(c, 1, 1, -1), groups=c)
    return F.conv2d(F.pad(y, (0, 0, radius, radius), mode=mode), k.view(1, 1, -1, 1).expand(c, 1, -1, 1), groups=c)


def legacy_decode(model, outputs: dict, n: int) -> torch.Tensor:
    """GraspZoo's decoder before the fast path: every map smoothed whole, ``max_pool2d`` NMS."""
    hp = model.hp.decoding
    if isinstance(model, GaussianGCNN) and model.hp.ggt:
        q, angle, width = model.grasp_maps(outputs)
    else:
        q = gaussian_blur(outputs["quality"], hp.quality_sigma)[:, 0]
        cs = gaussian_blur(torch.cat([outputs["cos"], outputs["sin"]], 1), hp.angle_sigma)
        angle = 0.5 * torch.atan2(cs[:, 1], cs[:, 0])
        width = gaussian_blur(outputs["width"], hp.width_sigma)[:, 0] * model.hp.targets.max_width
    b, h, w = q.shape
    window = max(1, int(hp.nms_window) | 1)
    is_peak = (q >= _legacy_box_max(q, window)) & (q > hp.quality_threshold)
    flat = torch.arange(h * w, dtype=q.dtype).view(1, h, w).expand(b, h, w)
    first = -_legacy_box_max(-torch.where(is_peak, flat, torch.full_like(flat, h * w)), window)
    is_peak &= flat == first
    top, idx = torch.where(is_peak, q, torch.full_like(q, -math.inf)).reshape(b, -1).topk(n, dim=1)
    rows = torch.stack([(idx % w).to(q.dtype), torch.div(idx, w, rounding_mode="floor").to(q.dtype),
                        torch.gather(angle.reshape(b, -1), 1, idx), torch.gather(width.reshape(b, -1), 1, idx), top], -1)
    return torch.where(torch.isfinite(top)[..., None], rows, torch.full_like(rows, math.nan))


def prepared_input(model, depths: list[np.ndarray], device) -> torch.Tensor:
    x = torch.cat([model.image_tensor(d) for d in depths]).to(device)
    m = model.size_multiple
    return F.pad(x, (0, (-x.shape[-1]) % m, 0, (-x.shape[-2]) % m), mode="replicate")


def train_pipeline(model, depths: list[np.ndarray], device) -> np.ndarray:
    h, w = depths[0].shape
    out = {k: v[..., :h, :w] for k, v in train_network(model, prepared_input(model, depths, device)).items()}
    return legacy_decode(model, out, n=5).cpu().numpy()


def fast_pipeline(model, depths: list[np.ndarray], device) -> list:
    return model.predict_grasps(depths, n=5)


# -- measurements -----------------------------------------------------------------------------------
def _register_deform_conv_flops() -> None:
    import torchvision  # noqa: F401  (registers torchvision::deform_conv2d)
    from torch.utils.flop_counter import register_flop_formula

    @register_flop_formula(torch.ops.torchvision.deform_conv2d)
    def _deform_conv_flop(input_shape, weight_shape, *args, out_shape=None, **kwargs) -> int:
        b, cout, ho, wo = out_shape
        _, cin, kh, kw = weight_shape
        return 2 * b * cout * ho * wo * cin * kh * kw


_register_deform_conv_flops()


def count_gflop(fn, x) -> float:
    with FlopCounterMode(display=False) as counter:
        fn(x)
    return counter.get_total_flops() / 1e9 / x.shape[0]


def matmul_ceiling(device: str, n: int = 2048, repeats: int = 10) -> float:
    """Best GFLOP/s of an ``n × n`` float32 matmul."""
    a = torch.rand(n, n, device=device)
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    a @ a
    sync()
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        a @ a
        sync()
        best = min(best, time.perf_counter() - t)
    return 2 * n ** 3 / best / 1e9


@torch.inference_mode()
def bench_device(models: dict, scenes: dict, device: str, repeats: int) -> dict:
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    fasts = {}
    for name, model in models.items():
        model.to(device)
        fasts[name] = model.to_inference()
    res = {}
    for name, model in models.items():
        x = prepared_input(model, scenes[name][:1], device)
        res[name] = {"parameters": sum(p.numel() for p in model.parameters()), "input": list(x.shape[-2:]),
                     "gflop_per_image": count_gflop(lambda t: train_network(model, t), x),
                     "gflop_per_image_fast": count_gflop(fasts[name], x)}
    for b in BATCHES:
        reps = repeats if (b == 1 or device == "cuda") else max(3, repeats // 3)
        inputs = {name: prepared_input(m, scenes[name][:b], device) for name, m in models.items()}
        jobs = {
            ("forward", "fast"): lambda name: fasts[name](inputs[name]),
            ("forward", "train"): lambda name: train_network(models[name], inputs[name]),
            ("pipeline", "fast"): lambda name: fast_pipeline(models[name], scenes[name][:b], device),
            ("pipeline", "train"): lambda name: train_pipeline(models[name], scenes[name][:b], device),
        }
        for (kind, path), job in jobs.items():
            times: dict[str, list[float]] = {name: [] for name in models}
            beside: dict[str, list[float]] = {name: [] for name in models}     # ceiling just before each call
            side_by_side = kind == "forward" and path == "fast"
            for name in models:
                job(name)                               # warm-up
            sync()
            for _ in range(reps):
                for name in models:
                    if side_by_side:
                        beside[name].append(matmul_ceiling(device, repeats=2))
                    job(name)                           # the model's own warm-up call, as in a closed loop
                    sync()
                    t = time.perf_counter()
                    job(name)
                    sync()
                    times[name].append((time.perf_counter() - t) * 1000)
            for name, ts in times.items():
                row = res[name].setdefault(f"batch{b}", {"repeats": reps}).setdefault(path, {})
                row[f"{kind}_ms"] = min(ts)
                row[f"{kind}_ms_median"] = statistics.median(ts)
                row[f"{kind}_ms_per_image"] = min(ts) / b
                if kind == "forward":
                    row["gflops_per_s"] = res[name]["gflop_per_image"] * b / (min(ts) / 1000)
                if side_by_side:
                    fracs = [res[name]["gflop_per_image"] * b / (t / 1000) / c for t, c in zip(ts, beside[name])]
                    row["ceiling_beside_gflops"] = beside[name]
                    row["fraction_of_ceiling_beside"] = max(fracs)
                    row["fraction_of_ceiling_beside_median"] = statistics.median(fracs)
            print(f"  {device} batch {b:2d} {kind:8s} {path:5s} done", flush=True)
    for model in models.values():
        model.cpu()
    return res


ISSUE_CEILING_GFLOPS = 180.0   # the issue's figure for a 2048² matmul on a 2-core machine like CI's


def evaluate_targets(res: dict, ceiling: float) -> dict:
    """The issue's targets, each with the figures it was judged on.

    The GG-CNN floor is judged twice: at the ceiling measured in this run (the strict reading)
    and at the issue's 180 GFLOP/s (its "≈ 12 ms"), since a machine whose matmul runs faster than
    the issue's moves the first limit but not the second.
    """
    out = {}
    g = res.get("ggcnn")
    if g is not None:
        pipe = g["batch1"]["fast"]["pipeline_ms_per_image"]
        for key, gflops in (("measured_ceiling", ceiling), ("issue_ceiling_180", ISSUE_CEILING_GFLOPS)):
            floor_ms = g["gflop_per_image"] / gflops * 1000
            out[f"ggcnn_pipeline_b1_within_2x_floor_at_{key}"] = {
                "pipeline_ms": pipe, "ceiling_gflops": gflops, "floor_ms": floor_ms, "limit_ms": 2 * floor_ms,
                "met": pipe <= 2 * floor_ms}
        speedup = g["batch1"]["train"]["pipeline_ms_per_image"] / pipe
        out["ggcnn_pipeline_b1_3x_faster_than_training_path"] = {"speedup": speedup, "met": speedup >= 3}
    for name, row in res.items():
        fast = row["batch16"]["fast"]
        frac = fast["gflops_per_s"] / ceiling
        beside = fast["fraction_of_ceiling_beside"]
        # judged side by side: each call's GFLOP/s over the matmul timed just before it (the
        # best round), since a shared machine's speed drifts over a run; the run-wide ratio beside it
        out[f"{name}_b16_at_least_half_of_ceiling"] = {"fraction_side_by_side": beside, "fraction_run_ceiling": frac,
                                                       "met": beside >= 0.5}
    return out


def draw_chart(record: dict, path: Path) -> None:
    """Per device: ms per image (fast vs train, forward / pipeline, batch 1 / 16) and GFLOP/s at
    batch 16 against the matmul ceiling (matplotlib, :func:`zoo.charts.bars`)."""
    from zoo.charts import bars

    times = [("batch1", "train", "forward_ms_per_image", "train fwd b1"), ("batch1", "fast", "forward_ms_per_image", "fast fwd b1"),
             ("batch1", "train", "pipeline_ms_per_image", "train pipe b1"), ("batch1", "fast", "pipeline_ms_per_image", "fast pipe b1"),
             ("batch16", "train", "forward_ms_per_image", "train fwd b16"), ("batch16", "fast", "forward_ms_per_image", "fast fwd b16")]
    rates = [("batch16", "train", "gflops_per_s", "train b16"), ("batch16", "fast", "gflops_per_s", "fast b16")]
    panels = []
    for device, res in record["results"].items():
        names = list(res)
        groups = [n.replace("gaussian_gcnn:", "G-GCNN ") for n in names]
        ceiling = record["ceiling_gflops"][device]
        panels.append((f"{device}: ms per image (min of repeats), lower is better", groups,
                       {s[3]: [res[n][s[0]][s[1]][s[2]] for n in names] for s in times}, []))
        panels.append((f"{device}: achieved GFLOP/s at batch 16", groups,
                       {s[3]: [res[n][s[0]][s[1]][s[2]] for n in names] for s in rates},
                       [(ceiling, f"matmul ceiling {ceiling:.0f}", "-"), (ceiling / 2, "50% of it", "--")]))
    bars(path, "", ["ms per image", "GFLOP/s"] * len(record["results"]), panels)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=None, help="square input side for every model (default: 300 GG-CNN/GG-CNN2, 224 others)")
    ap.add_argument("--repeats", type=int, default=10, help="timed runs per measurement (a third, at least 3, at CPU batch 16)")
    ap.add_argument("--quick", action="store_true", help="short run: 6 repeats at batch 1, 3 at batch 16")
    ap.add_argument("--devices", default="cpu,cuda", help="comma-separated; cuda is skipped when absent")
    ap.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    ap.add_argument("--models", default=None, help="comma-separated subset, e.g. ggcnn,gaussian_gcnn:full (default: all)")
    ap.add_argument("--allocator", choices=("retain", "glibc"), default="retain",
                    help="retain: zoo.planar.fast.retain_freed_memory(), as zoo predict / simulate run; "
                         "glibc: the C library's defaults")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "planar_latency.json")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    retained = retain_freed_memory() if args.allocator == "retain" else False
    repeats = 6 if args.quick else args.repeats
    torch.manual_seed(0)
    models = build_models()
    if args.models:
        wanted = args.models.split(",")
        unknown = sorted(set(wanted) - set(models))
        if unknown:
            ap.error(f"unknown model(s) {unknown}; choose from {sorted(models)}")
        models = {k: v for k, v in models.items() if k in wanted}
    scenes = {}
    for name, model in models.items():
        side = args.size or (300 if name in ("ggcnn", "ggcnn2") else 224)
        gen = SyntheticPlanarGenerator(size=(side, side), seed=0)
        scenes[name] = [gen.sample(i)["depth"] for i in range(max(BATCHES))]
    devices = [d for d in args.devices.split(",") if d == "cpu" or (d == "cuda" and torch.cuda.is_available())]
    record = {
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "torch": torch.__version__,
                    "threads": torch.get_num_threads(), "load_average_before": os.getloadavg(),
                    "allocator": args.allocator, "freed_memory_retained": retained,
                    "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None},
        "command": " ".join(["python benchmarks/planar_latency.py", *sys.argv[1:]]),
        "paper": "Li et al. (2022): 9-10 ms per image on an RTX 2080Ti (Gaussian-GCNN)",
        "ceiling_gflops": {}, "ceiling_gflops_runs": {}, "results": {}, "targets": {},
    }
    for device in devices:
        before = matmul_ceiling(device)
        print(f"{device}: matmul ceiling {before:.0f} GFLOP/s", flush=True)
        res = bench_device(models, scenes, device, repeats)
        after = matmul_ceiling(device)
        ceiling = max(before, after)
        record["ceiling_gflops"][device] = ceiling
        record["ceiling_gflops_runs"][device] = [before, after]
        for name, row in res.items():
            row["floor_ms"] = row["gflop_per_image"] / ceiling * 1000
            row["fraction_of_ceiling_b16_fast"] = row["batch16"]["fast"]["gflops_per_s"] / ceiling
            print(f"{device:4s} {name:24s} {row['gflop_per_image']:6.2f} GFLOP  " + "  ".join(
                f"b{b}: fwd {row[f'batch{b}']['fast']['forward_ms_per_image']:6.1f}/{row[f'batch{b}']['train']['forward_ms_per_image']:6.1f}"
                f" pipe {row[f'batch{b}']['fast']['pipeline_ms_per_image']:6.1f}/{row[f'batch{b}']['train']['pipeline_ms_per_image']:6.1f}"
                for b in BATCHES) + f"  ms/img fast/train;  b16 fast {row['batch16']['fast']['gflops_per_s']:5.0f} GFLOP/s"
                f" = {100 * row['fraction_of_ceiling_b16_fast']:.0f}% of {ceiling:.0f}"
                f" ({100 * row['batch16']['fast']['fraction_of_ceiling_beside']:.0f}% side by side)", flush=True)
        record["results"][device] = res
        record["targets"][device] = evaluate_targets(res, ceiling)
        for key, t in record["targets"][device].items():
            figures = ", ".join(f"{k}={v:.3g}" for k, v in t.items() if k != "met")
            print(f"  target {key}: {'MET' if t['met'] else 'not met'} ({figures})")
    record["machine"]["load_average_after"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=2) + "\n")
    draw_chart(record, args.out.with_suffix(".png"))
    print(f"wrote {args.out} and {args.out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
