"""TOG scaling in the number of grasps: TOG-v1 (coupled) and TOG-v2 (decoupled), side by side,
each on its current path and on the original torch ops, and a training step of each.

    .venv/bin/python benchmarks/tog_scaling.py [--ns 1,10,100,1000,10000] [--repeats 3]
        [--devices cpu,cuda] [--threads 1,2] [--v1-budget 60] [--train-steps 3]

For each device and N, the wall time and the peak memory of ``model.score(points, task, grasps)``
on one 1,024-point cloud with N random grasps, for both models with their default constructors
and random weights (eval mode; the time covers everything ``score`` does: control points, the
encoder, every grasp). Times are the minimum over ``--repeats`` calls after a first call (whose
memory is the figure reported); medians too, and the process CPU time of the fastest call.

Each model is measured twice in the same process, one after the other at every N: its current
path (on the CPU the compiled kernels of ``zoo.tog.contact``: grid kNN and blocked contact MLP,
compiled FPS and ball query) and ``reference`` — the same call inside
``zoo.tog.pointops.reference_ops()``, i.e. the original torch formulations (``topk`` kNN over
the full distance matrix, the ``(6G, k, C)`` contact tensor, ``gather``, ``amax``). The marginal
cost per grasp is the slope between the two largest measured N. The training figure is one
optimiser step (forward, loss, backward, AdamW) on a batch of ``--train-batch`` clouds of 1,024
points with ``--train-grasps`` grasps each (the TOG DataModule's defaults, 8 and 32), current
path and reference path alternating, minimum over ``--train-steps`` steps.

Memory: on the CPU the growth of the resident set size over the first ``score`` call — the peak
of ``/proc/self/statm`` sampled every 0.5 ms by a thread during the call, minus the RSS before it
(freed memory is handed back with ``malloc_trim`` first), i.e. what scoring adds on top of the
loaded model; ``--isolate`` runs each (model, N) in a fresh process and reads the peak RSS growth
from ``getrusage`` instead (exact, but a process start per figure). On CUDA
``torch.cuda.max_memory_allocated`` above the allocation before the call.

TOG-v1 encodes the cloud once per grasp, so its time is linear in N: when the next N would take
longer than ``--v1-budget`` seconds (predicted from the last measurement), it is not run but
extrapolated linearly from the largest measured N (time per grasp × N; memory stays that of the
largest measured N, since v1 encodes ``grasp_chunk`` grasps at a time) and flagged
``"extrapolated": true``. Targets for TOG-v2's current path: N = 10,000 in <= 100 ms, <= 10 µs
per extra grasp, peak memory <= 500 MB; its growth t(10,000) / t(1) is reported.

``--threads`` is a comma-separated list of torch intra-op thread counts (the compiled kernels
split their work over as many): every figure is measured at each, one after the other in the same
process, and reported under ``"cpu, 1 thread"``, ``"cpu, 2 threads"`` (or plain ``"cpu"`` for a
single count). Each figure carries wall time and the process CPU time of the same call. On a
shared machine the CPU time is the steadier reading: wall time there includes the time the
process waits for a core (and, with OpenMP's default active wait, torch's idle threads spin
against the busy ones; ``OMP_WAIT_POLICY=passive`` in the environment turns that off).

Writes ``benchmarks/out/tog_scaling.json`` and a log-log chart ``benchmarks/out/tog_scaling.png``
(OpenCV; matplotlib is not a dependency).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import torch  # noqa: E402

MODELS = ("tog_v1", "tog_v2")
PATHS = ("", "_reference")  # result keys: the current path, the original torch ops
TARGETS = {"time_ms_at_10000": 100.0, "marginal_us_per_grasp": 10.0, "peak_mem_mb": 500.0}


def scene(n_grasps: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """A 1,024-point object-sized cloud and ``n_grasps`` random poses around it."""
    g = torch.Generator().manual_seed(seed)
    pts = torch.randn(1024, 3, generator=g)
    pts = pts / pts.norm(dim=1, keepdim=True) * torch.tensor([0.08, 0.05, 0.04])
    q = torch.randn(n_grasps, 4, generator=g)
    q = q / q.norm(dim=1, keepdim=True)
    w, x, y, z = q.unbind(1)
    rot = torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                       2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                       2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], 1).view(-1, 3, 3)
    poses = torch.eye(4).repeat(n_grasps, 1, 1)
    poses[:, :3, :3] = rot
    poses[:, :3, 3] = torch.randn(n_grasps, 3, generator=g) * 0.05
    return pts, poses


def build(name: str, device: str):
    from zoo.registry import get

    torch.manual_seed(0)
    return get(name)().eval().to(device)


def _rss_kb() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") // 1024


class _PeakRSS:
    """Peak RSS (kB) seen by a sampling thread while the ``with`` block runs."""

    def __enter__(self):
        import threading

        self.peak, self._stop = _rss_kb(), threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def _run(self):
        while not self._stop.is_set():
            self.peak = max(self.peak, _rss_kb())
            time.sleep(0.0005)

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.peak = max(self.peak, _rss_kb())


def _trim() -> None:
    import ctypes
    import gc

    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except OSError:
        pass


def _ops(reference: bool):
    import contextlib

    from zoo.tog.pointops import reference_ops

    return reference_ops() if reference else contextlib.nullcontext()


def measure(name: str, n: int, device: str, repeats: int, isolated: bool = False, reference: bool = False) -> dict:
    """Time (ms) and peak memory (MB) of scoring ``n`` grasps, in this process."""
    with _ops(reference):
        return _measure(name, n, device, repeats, isolated)


def _measure(name: str, n: int, device: str, repeats: int, isolated: bool) -> dict:
    model = build(name, device)
    pts, poses = scene(n)
    pts, poses = pts.to(device), poses.to(device)
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    if device == "cuda":
        model.score(pts, 0, poses[:1])  # CUDA context and kernels, outside the figures
        sync()
        torch.cuda.reset_peak_memory_stats()
        before = torch.cuda.memory_allocated()
    else:
        _trim()
        before = _rss_kb()
    with _PeakRSS() as rss:
        t = time.perf_counter()
        model.score(pts, 0, poses)
        sync()
        first = (time.perf_counter() - t) * 1000
    if device == "cuda":
        mem = (torch.cuda.max_memory_allocated() - before) / 2 ** 20
    elif isolated:
        mem = max(0, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
    else:
        mem = max(0, rss.peak - before) / 1024
    times, cpu = [], []
    reps = repeats if first < 10_000 else 1
    for _ in range(reps):
        t, c = time.perf_counter(), time.process_time()
        model.score(pts, 0, poses)
        sync()
        times.append((time.perf_counter() - t) * 1000)
        cpu.append((time.process_time() - c) * 1000)
    return {"n": n, "time_ms": min(times), "time_ms_median": statistics.median(times), "first_call_ms": first,
            "cpu_ms": cpu[times.index(min(times))], "peak_mem_mb": mem, "repeats": reps, "extrapolated": False}


def run_worker(name: str, n: int, device: str, repeats: int, threads: int, reference: bool = False) -> dict:
    """:func:`measure` in a fresh process (CPU: so that the peak RSS is this measurement's own)."""
    cmd = [sys.executable, __file__, "--worker", name, str(n), device, str(repeats), "--threads", str(threads)]
    cmd += ["--worker-reference"] if reference else []
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "PYTHONPATH": str(ROOT)}
    out = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=3600)
    if out.returncode != 0:
        raise RuntimeError(f"worker {name} N={n} on {device} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def warm_up(device: str) -> None:
    """One small ``score`` and training forward per model: imports and loads the compiled kernels
    (a one-off per process, from the on-disk cache after the first run) outside the figures."""
    pts, poses = scene(8)
    batch = training_batch(2, 4, device)
    for name in MODELS:
        model = build(name, device)
        with torch.no_grad():
            model.score(pts.to(device), 0, poses.to(device))
        model.train()(batch)


def bench_device(device: str, ns: list[int], repeats: int, threads: int, v1_budget_s: float, isolate: bool) -> dict:
    warm_up(device)
    res: dict[str, list[dict]] = {}
    for name in MODELS:
        for path in PATHS:
            res[name + path] = []
        for n in ns:
            for path in PATHS:  # current and reference path one after the other at each N
                key, rows = name + path, res[name + path]
                if name == "tog_v1" and rows:
                    last = rows[-1]
                    predicted_s = last["time_ms"] / last["n"] * n / 1000
                    if predicted_s > v1_budget_s:
                        rows.append({"n": n, "time_ms": last["time_ms"] / last["n"] * n, "time_ms_median": None,
                                     "first_call_ms": None, "cpu_ms": None, "peak_mem_mb": last["peak_mem_mb"], "repeats": 0,
                                     "extrapolated": True, "from_n": last["n"] if not last["extrapolated"] else last["from_n"]})
                        print(f"{device:4s} {key:18s} N={n:6d}  ~{rows[-1]['time_ms']:10.1f} ms (extrapolated: predicted "
                              f"{predicted_s:.0f} s > --v1-budget {v1_budget_s:.0f} s)", flush=True)
                        continue
                if device == "cpu" and isolate:
                    row = run_worker(name, n, device, repeats, threads, reference=bool(path))
                else:
                    with torch.no_grad():
                        row = measure(name, n, device, repeats, reference=bool(path))
                rows.append(row)
                print(f"{device:4s} {key:18s} N={n:6d}  {row['time_ms']:10.1f} ms  (median {row['time_ms_median']:.1f}, "
                      f"cpu {row['cpu_ms']:.1f})  peak +{row['peak_mem_mb']:.1f} MB", flush=True)
    res["summary"] = {key: summarise(res[key]) for key in list(res) if key.startswith("tog_")}
    v2 = res["summary"]["tog_v2"]
    if v2.get("ratio_max_n_to_1") is not None:
        print(f"{device:4s} tog_v2 time(N={v2['max_n']}) / time(N=1) = {v2['ratio_max_n_to_1']:.2f}; "
              f"{v2['marginal_us_per_grasp']:.2f} us per extra grasp", flush=True)
    res["targets"] = targets(res["tog_v2"], v2, threads if device == "cpu" else None)
    return res


def summarise(rows: list[dict]) -> dict:
    """Growth t(N_max) / t(1) and the marginal cost per grasp (slope between the two largest measured N, µs)."""
    real = [r for r in rows if not r["extrapolated"]]
    t = {r["n"]: r["time_ms"] for r in real}
    out: dict = {"max_n": max(t) if t else None, "ratio_max_n_to_1": None, "marginal_us_per_grasp": None}
    if 1 in t and len(t) > 1:
        out["ratio_max_n_to_1"] = t[max(t)] / t[1]
    if len(real) >= 2:
        a, b = sorted(real, key=lambda r: r["n"])[-2:]
        out["marginal_us_per_grasp"] = (b["time_ms"] - a["time_ms"]) / (b["n"] - a["n"]) * 1000
        out["marginal_cpu_us_per_grasp"] = (b["cpu_ms"] - a["cpu_ms"]) / (b["n"] - a["n"]) * 1000
        out["marginal_between"] = [a["n"], b["n"]]
    return out


def targets(rows: list[dict], summary: dict, threads: int | None = None) -> dict:
    """TOG-v2's targets (current path): N = 10,000 in <= 100 ms, <= 10 µs per extra grasp, <= 500 MB.

    On the CPU also the process CPU time at N = 10,000 and the marginal CPU time per grasp, each
    divided by the thread count, against the same targets: the wall times the call would take with
    each of its threads busy on a core of its own (a reading for a shared machine, where the wall
    time includes waiting for a core; it assumes the work splits evenly over the threads)."""
    at = {r["n"]: r for r in rows if not r["extrapolated"]}
    out = {}
    if 10_000 in at:
        out["time_ms_at_10000"] = {"value": at[10_000]["time_ms"], "target": TARGETS["time_ms_at_10000"],
                                   "met": at[10_000]["time_ms"] <= TARGETS["time_ms_at_10000"]}
        if threads and at[10_000].get("cpu_ms") is not None:
            v = at[10_000]["cpu_ms"] / threads
            out["cpu_ms_per_thread_at_10000"] = {"value": v, "target": TARGETS["time_ms_at_10000"],
                                                 "met": v <= TARGETS["time_ms_at_10000"]}
    if summary.get("marginal_us_per_grasp") is not None:
        v = summary["marginal_us_per_grasp"]
        out["marginal_us_per_grasp"] = {"value": v, "target": TARGETS["marginal_us_per_grasp"], "met": v <= TARGETS["marginal_us_per_grasp"]}
        if threads and summary.get("marginal_cpu_us_per_grasp") is not None:
            v = summary["marginal_cpu_us_per_grasp"] / threads
            out["marginal_cpu_us_per_grasp_per_thread"] = {"value": v, "target": TARGETS["marginal_us_per_grasp"],
                                                           "met": v <= TARGETS["marginal_us_per_grasp"]}
    if at:
        v = max(r["peak_mem_mb"] for r in at.values())
        out["peak_mem_mb"] = {"value": v, "target": TARGETS["peak_mem_mb"], "met": v <= TARGETS["peak_mem_mb"]}
    return out


def training_batch(b: int, g: int, device: str) -> dict:
    """``b`` benchmark clouds with ``g`` random grasps each, labels in {1, 0, -1}, in the TOG contract."""
    from zoo.tog.module import control_points_from_poses

    pts, cps = [], []
    for i in range(b):
        p, poses = scene(g, seed=i)
        pts.append(p)
        cps.append(control_points_from_poses(poses))
    labels = torch.randint(-1, 2, (b, g), generator=torch.Generator().manual_seed(1)).float()
    labels[:, 0] = 1.0
    return {"points": torch.stack(pts).to(device), "task": torch.zeros(b, dtype=torch.long, device=device),
            "object_class": torch.zeros(b, dtype=torch.long, device=device),
            "control_points": torch.stack(cps).to(device), "labels": labels.to(device)}


def bench_training(device: str, b: int, g: int, steps: int) -> list[dict]:
    """ms per optimiser step and samples/s of both models, current and reference path alternating."""
    batch = training_batch(b, g, device)
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    rows = []
    for name in MODELS:
        models = {}
        for path in PATHS:
            model = build(name, device).train()
            models[path] = (model, torch.optim.AdamW(model.parameters(), lr=1e-3))
        times: dict[str, list[float]] = {p: [] for p in PATHS}
        cpu: dict[str, list[float]] = {p: [] for p in PATHS}
        for i in range(steps + 1):  # the first step of each warms up (kernel compilation, allocator)
            for path, (model, opt) in models.items():
                with _ops(bool(path)):
                    t, c = time.perf_counter(), time.process_time()
                    loss = model.compute_loss(model(batch), batch)["loss"]
                    opt.zero_grad()
                    loss.backward()
                    opt.step()
                    sync()
                    if i:
                        times[path].append((time.perf_counter() - t) * 1000)
                        cpu[path].append((time.process_time() - c) * 1000)
        for path in PATHS:
            best = min(times[path])
            rows.append({"model": name, "path": "reference" if path else "current", "batch": b, "grasps_per_sample": g,
                         "ms_per_step": best, "ms_per_step_median": statistics.median(times[path]),
                         "cpu_ms_per_step": cpu[path][times[path].index(best)], "samples_per_s": b / best * 1000, "steps": steps})
        cur, ref = rows[-2], rows[-1]
        cur["speedup_vs_reference"] = ref["ms_per_step"] / cur["ms_per_step"]
        print(f"{device:4s} train {name}: {cur['ms_per_step']:.1f} ms/step ({cur['samples_per_s']:.1f} samples/s) vs reference "
              f"{ref['ms_per_step']:.1f} ms/step ({ref['samples_per_s']:.1f} samples/s): {cur['speedup_vs_reference']:.2f}x", flush=True)
    return rows


def draw_chart(results: dict, path: Path) -> None:
    """Per device: time vs N (log-log) of both models, current path and reference (thin); dashed where extrapolated."""
    from matplotlib.figure import Figure

    colours = {"tog_v1": "tab:red", "tog_v2": "tab:blue", "tog_v1_reference": "lightcoral", "tog_v2_reference": "lightsteelblue"}
    series = [m + p for m in MODELS for p in PATHS]
    labels = {"tog_v1": "TOG-v1", "tog_v2": "TOG-v2", "tog_v1_reference": "v1 ref.", "tog_v2_reference": "v2 ref."}
    fig = Figure(figsize=(5.6 * len(results), 4.2), dpi=100, layout="constrained")
    axes = fig.subplots(1, len(results), squeeze=False)[0]
    for ax, (device, res) in zip(axes, results.items()):
        for m in series:
            rows = res.get(m, [])
            if not rows:
                continue
            width = 1.0 if m.endswith("_reference") else 2.0
            measured = [r for r in rows if not r["extrapolated"]]
            ax.plot([r["n"] for r in measured], [r["time_ms"] for r in measured], "-o", color=colours[m], lw=width,
                    ms=4, label=labels[m])
            # the extrapolated points, dashed from the last measured one, open markers
            tail = [r for r in rows if r["extrapolated"]]
            if tail:
                ext = ([measured[-1]] if measured else []) + tail
                ax.plot([r["n"] for r in ext], [r["time_ms"] for r in ext], "--", color=colours[m], lw=width)
                ax.plot([r["n"] for r in tail], [r["time_ms"] for r in tail], "o", mfc="none", color=colours[m], ms=5)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("grasps scored (N)")
        ax.set_ylabel("score() wall time (ms)")
        ax.set_title(f"{device}: score() wall time vs grasps (dashed, open markers: extrapolated)", fontsize="small")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(loc="upper left", fontsize="small")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ns", default="1,10,100,1000,10000", help="comma-separated numbers of grasps")
    ap.add_argument("--repeats", type=int, default=3, help="timed calls per measurement (1 when a call takes > 10 s)")
    ap.add_argument("--devices", default="cpu,cuda", help="comma-separated; cuda is skipped when absent")
    ap.add_argument("--threads", default="2", help="comma-separated torch intra-op thread counts on the CPU (the compiled kernels use as many)")
    ap.add_argument("--v1-budget", type=float, default=60.0, help="seconds; TOG-v1 beyond this is extrapolated")
    ap.add_argument("--isolate", action="store_true", help="CPU: one fresh process per figure (getrusage peak RSS)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "out" / "tog_scaling.json")
    ap.add_argument("--train-batch", type=int, default=8, help="clouds per training step (0: no training figure)")
    ap.add_argument("--train-grasps", type=int, default=32, help="grasps per cloud in the training step")
    ap.add_argument("--train-steps", type=int, default=3, help="timed training steps per model and path")
    ap.add_argument("--worker", nargs=4, metavar=("MODEL", "N", "DEVICE", "REPEATS"), help=argparse.SUPPRESS)
    ap.add_argument("--worker-reference", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    try:
        thread_counts = [int(v) for v in str(args.threads).split(",")]
    except ValueError:
        ap.error(f"--threads must be comma-separated integers, got {args.threads!r}")
    if not thread_counts or min(thread_counts) < 1:
        ap.error(f"--threads must be >= 1, got {args.threads!r}")
    torch.set_num_threads(thread_counts[0])
    if args.worker:
        name, n, device, repeats = args.worker
        with torch.no_grad():
            print(json.dumps(measure(name, int(n), device, int(repeats), isolated=True, reference=args.worker_reference)))
        return
    ns = [int(v) for v in args.ns.split(",")]
    devices = [d for d in args.devices.split(",") if d == "cpu" or (d == "cuda" and torch.cuda.is_available())]
    from zoo.registry import get

    record = {
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "torch": torch.__version__,
                    "threads": thread_counts, "load_average": os.getloadavg(),
                    "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY", "(default)"),
                    "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None},
        "command": " ".join(["python benchmarks/tog_scaling.py", *sys.argv[1:]]),
        "setup": "one 1,024-point cloud, N random grasps, default constructors, random weights, eval mode",
        "parameters": {m: sum(p.numel() for p in get(m)().parameters()) for m in MODELS},
        "memory": ("CPU: peak-RSS growth over the first score() call (" + ("fresh process per figure, getrusage" if args.isolate
                   else "sampled every 0.5 ms, after malloc_trim") + "); CUDA: max_memory_allocated above the start"),
        "v1_budget_s": args.v1_budget,
        "paths": {"current": "the default path (CPU: compiled kernels of zoo.tog.contact)",
                  "reference": "inside zoo.tog.pointops.reference_ops(): the original torch formulations"},
        "results": {},
        "training": {},
    }
    for device in devices:
        for threads in thread_counts if device == "cpu" else thread_counts[:1]:
            torch.set_num_threads(threads)
            label = device if device != "cpu" or len(thread_counts) == 1 else f"cpu, {threads} thread{'s' * (threads > 1)}"
            print(f"-- {label}: {threads} intra-op thread(s)", flush=True)
            record["results"][label] = bench_device(device, ns, args.repeats, threads, args.v1_budget, args.isolate)
            if args.train_batch > 0:
                record["training"][label] = bench_training(device, args.train_batch, args.train_grasps, args.train_steps)
    record["machine"]["load_average_after"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=2) + "\n")
    draw_chart(record["results"], args.out.with_suffix(".png"))
    print(f"wrote {args.out} and {args.out.with_suffix('.png')}")


if __name__ == "__main__":
    main()
