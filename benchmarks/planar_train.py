"""Planar training steps, fast training path vs plain path, side by side in one run.

    .venv/bin/python benchmarks/planar_train.py [--sizes 96 128 192] [--batch 8] [--threads 1]
                                                [--repeats 3] [--variants all|ablations] [--models ...]

One training step = forward + loss (targets rendered from the rectangles, as in training) +
backward + Adam step (the model's ``configure_optimizers()``: Adam's fused kernel on the fast
path), on a batch of ``--batch`` random depth images with 8 rectangles each.
Models: GG-CNN, GG-CNN2, GR-ConvNet and Gaussian-GCNN with every combination of ``dcn``,
``glff``, ``ggt`` and ``scales`` (``--variants ablations``: the six ablation rows, at 3 scales,
and the full model at 1 scale). Paths: ``fast`` (``model.fast_train: true``, the default;
:mod:`zoo.planar.fast_train`) and ``plain`` (``false``), built from the same weights.

Each repeat goes round every model, size and path in turn (the two paths of a model one right
after the other, so load from elsewhere on a shared machine falls on both alike) after one
untimed warm-up step each; ``ms`` is the median over the repeats and ``ratio`` plain / fast of
the medians (``ratio_paired``: the median of the per-repeat ratios). ``gflop``: the FLOPs of one
step (forward and backward; 2 per multiply-add) counted with
``torch.utils.flop_counter.FlopCounterMode`` - on the plain path torchvision's deformable
convolution, which the counter does not know, counts as the convolution it generalises
(backward twice that), on the fast path its matrix product counts. ``ceiling_gflops``: a 2048²
float32 matrix product at the same thread count, timed in the same run (best of before and
after); ``fraction_of_ceiling`` = ``gflop / (ms / 1000) / ceiling``. ``targets_ms``: the target
rendering alone (what the loss renders per step). ``conv_share_fast`` (always measured, from
``torch.profiler`` over one fast step after the timed ones): the share of that step's CPU time in
oneDNN's convolution forward and backward (``aten::mkldnn_convolution``,
``aten::convolution_backward``), the convolutions the fast path keeps after its rewrites;
``bound_ratio`` = ``plain_ms / (fast_ms × conv_share_fast)``, the plain / fast ratio no path with
those convolutions could pass even if everything else cost nothing. Nothing is asserted. Writes
``benchmarks/out/planar_train.json``.
"""
from __future__ import annotations

import argparse
import copy
import dataclasses
import itertools
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402
from torch.utils.flop_counter import FlopCounterMode, register_flop_formula  # noqa: E402

from zoo.planar import GGCNN, GGCNN2, GaussianGCNN, GRConvNet  # noqa: E402
from zoo.planar.gaussian_gcnn import ABLATIONS  # noqa: E402

OUT = ROOT / "benchmarks" / "out" / "planar_train.json"


def _register_deform_conv_flops() -> None:
    """Count torchvision's deformable convolution as a convolution of its shapes (backward: 2×)."""
    try:
        import torchvision  # noqa: F401
    except ImportError:
        return

    def conv_flops(input_shape, weight_shape, out_shape) -> int:
        b, cout, ho, wo = out_shape
        return 2 * b * cout * ho * wo * weight_shape[1] * weight_shape[2] * weight_shape[3]

    @register_flop_formula(torch.ops.torchvision.deform_conv2d)
    def _fwd(input_shape, weight_shape, *args, out_shape=None, **kwargs) -> int:
        return conv_flops(input_shape, weight_shape, out_shape)

    @register_flop_formula(torch.ops.torchvision._deform_conv2d_backward)
    def _bwd(grad_shape, input_shape, weight_shape, *args, out_shape=None, **kwargs) -> int:
        return 2 * conv_flops(input_shape, weight_shape, grad_shape)


_register_deform_conv_flops()


def variants(which: str) -> dict[str, tuple[type, dict]]:
    out: dict[str, tuple[type, dict]] = {"ggcnn": (GGCNN, {}), "ggcnn2": (GGCNN2, {}), "grconvnet": (GRConvNet, {})}
    if which == "ablations":
        combos = [dict(flags, scales=3) for flags in ABLATIONS.values()] + [dict(ABLATIONS["full"], scales=1)]
    else:
        combos = [dict(dcn=d, glff=g, ggt=t, scales=s)
                  for d, g, t, s in itertools.product((False, True), (False, True), (False, True), (1, 3))]
    for c in combos:
        flags = [k for k in ("dcn", "glff", "ggt") if c[k]] or ["baseline"]
        out["gaussian_gcnn:" + ",".join(flags) + f",scales={c['scales']}"] = (GaussianGCNN, c)
    return out


def make_batch(batch: int, size: int, channels: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    img = 0.6 + 0.1 * torch.rand(batch, channels, size, size, generator=g)
    n = 8
    rects = torch.stack([
        size * (0.2 + 0.6 * torch.rand(batch, n, generator=g)),       # cx
        size * (0.2 + 0.6 * torch.rand(batch, n, generator=g)),       # cy
        torch.pi * (torch.rand(batch, n, generator=g) - 0.5),         # angle
        size * (0.12 + 0.15 * torch.rand(batch, n, generator=g)),     # width
        size * (0.05 + 0.08 * torch.rand(batch, n, generator=g)),     # jaw
    ], -1)
    return img, rects


CONV_OPS = ("aten::mkldnn_convolution", "aten::convolution_backward")


def conv_share(stepper: "Stepper", steps: int = 2) -> float:
    """Share of ``steps`` training steps' self CPU time spent in :data:`CONV_OPS` (torch.profiler)."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(steps):
            stepper.step()
    times = {e.key: e.self_cpu_time_total for e in prof.key_averages()}
    total = sum(times.values())
    return sum(times.get(k, 0.0) for k in CONV_OPS) / total if total else float("nan")


class Stepper:
    """One model on one path with its own Adam optimiser."""

    def __init__(self, model, fast: bool, img, grasps):
        self.model = copy.deepcopy(model)
        self.model.net.fast_train = fast
        self.model.hp = dataclasses.replace(self.model.hp, fast_train=fast)
        self.model.train()
        self.opt = self.model.configure_optimizers()      # Adam; fused on the fast path
        self.img, self.grasps = img, grasps

    def step(self) -> None:
        out = self.model(self.img)
        loss = self.model.compute_loss(out, self.grasps)["loss"]
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()

    def timed(self) -> float:
        t = time.perf_counter()
        self.step()
        return (time.perf_counter() - t) * 1000

    def gflop(self) -> float:
        with FlopCounterMode(display=False) as counter:
            out = self.model(self.img)
            self.model.compute_loss(out, self.grasps)["loss"].backward()
        self.model.zero_grad(set_to_none=True)
        return counter.get_total_flops() / 1e9

    def targets_ms(self) -> float:
        m = self.model
        with torch.no_grad():
            out = m(self.img)
        shapes = [(1, out["quality"].shape[-2:])]
        if isinstance(m, GaussianGCNN):
            shapes = [(s, out[("" if s == 1 else f"s{s}/") + "quality"].shape[-2:]) for s in m.net.strides]
        best = float("inf")
        for _ in range(3):
            t = time.perf_counter()
            for stride, shape in shapes:
                m.encode_targets(self.grasps, shape, stride) if isinstance(m, GaussianGCNN) \
                    else m.encode_targets(self.grasps, shape)
            best = min(best, (time.perf_counter() - t) * 1000)
        return best


def matmul_ceiling(n: int = 2048, reps: int = 5) -> float:
    a, b = torch.randn(n, n), torch.randn(n, n)
    torch.mm(a, b)
    best = float("inf")
    for _ in range(reps):
        t = time.perf_counter()
        torch.mm(a, b)
        best = min(best, time.perf_counter() - t)
    return 2 * n ** 3 / best / 1e9


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[96, 128, 192])
    ap.add_argument("--batch", type=int, default=8)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--variants", choices=["all", "ablations"], default="all")
    ap.add_argument("--models", nargs="*", default=None, help="names (or prefixes) of the variants to run")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args(argv)
    if args.batch < 1 or args.repeats < 1 or args.threads < 1 or min(args.sizes) < 16:
        ap.error("--batch, --repeats and --threads must be >= 1 and --sizes >= 16")
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    chosen = variants(args.variants)
    if args.models:
        chosen = {k: v for k, v in chosen.items() if any(k == m or k.startswith(m) for m in args.models)}
        if not chosen:
            ap.error(f"--models {args.models} matches none of {list(variants('all'))}")
    ceiling_before = matmul_ceiling()
    cases = []
    for size in args.sizes:
        for name, (cls, kw) in chosen.items():
            model = cls(**kw)
            img, grasps = make_batch(args.batch, size, model.input_channels)
            pair = {"plain": Stepper(model, False, img, grasps), "fast": Stepper(model, True, img, grasps)}
            cases.append({"model": name, "size": size, "steppers": pair, "ms": {"plain": [], "fast": []}})
    for case in cases:                        # warm-up and FLOP counts
        for path, st in case["steppers"].items():
            st.step()
            case[f"gflop_{path}"] = st.gflop()
        case["targets_ms"] = case["steppers"]["fast"].targets_ms()
    for _ in range(args.repeats):
        for case in cases:
            for path in ("plain", "fast"):
                case["ms"][path].append(case["steppers"][path].timed())
    ceiling = max(ceiling_before, matmul_ceiling())
    for case in cases:
        case["conv_share"] = conv_share(case["steppers"]["fast"])
    rows = []
    for case in cases:
        plain, fast = statistics.median(case["ms"]["plain"]), statistics.median(case["ms"]["fast"])
        rows.append({
            "model": case["model"], "size": case["size"], "batch": args.batch,
            "plain_ms": round(plain, 2), "fast_ms": round(fast, 2), "ratio": round(plain / fast, 3),
            "ratio_paired": round(statistics.median(p / f for p, f in zip(case["ms"]["plain"], case["ms"]["fast"])), 3),
            "gflop_plain": round(case["gflop_plain"], 3), "gflop_fast": round(case["gflop_fast"], 3),
            "fraction_of_ceiling_plain": round(case["gflop_plain"] / (plain / 1000) / ceiling, 4),
            "fraction_of_ceiling_fast": round(case["gflop_fast"] / (fast / 1000) / ceiling, 4),
            "targets_ms": round(case["targets_ms"], 2),
            "conv_share_fast": round(case["conv_share"], 3),
            "bound_ratio": round(plain / (fast * case["conv_share"]), 2) if case["conv_share"] > 0 else None,
        })
        print(f"{case['model']:32s} {case['size']:4d} px  plain {plain:8.1f} ms  fast {fast:8.1f} ms  "
              f"ratio {plain / fast:5.2f}  GFLOP {case['gflop_fast']:6.2f}  "
              f"{100 * rows[-1]['fraction_of_ceiling_fast']:4.1f}% of ceiling  targets {case['targets_ms']:.1f} ms  "
              f"convolutions {100 * case['conv_share']:.0f}% of the fast step (bound {rows[-1]['bound_ratio']}x)",
              flush=True)
    record = {
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "threads": args.threads,
                    "torch": torch.__version__, "load_average": list(os.getloadavg())},
        "command": "benchmarks/planar_train.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "ceiling_gflops": round(ceiling, 2), "repeats": args.repeats, "rows": rows,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=1))
    print(f"matrix-product ceiling {ceiling:.1f} GFLOP/s ({args.threads} thread(s)); wrote {args.out}")
    return record


if __name__ == "__main__":
    main()
