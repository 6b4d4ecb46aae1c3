"""Run every GraspZoo benchmark and write ``benchmarks/RESULTS.md`` (``make bench``).

    .venv/bin/python benchmarks/run_all.py            # 2-CPU-core sizes (under 20 minutes)
    .venv/bin/python benchmarks/run_all.py --full     # the scripts' own (larger) sizes, for a GPU machine
    .venv/bin/python benchmarks/run_all.py --only planar_latency tog_scaling   # refresh two sections

Each script runs in its own process, one after the other (never two at once, so they do not
disturb each other), writes its JSON (and PNG) into ``benchmarks/out/``; this driver then renders
every JSON record into Markdown tables under a description of the machine, with the exact command
that produced it and its wall time, and copies the PNGs next to ``RESULTS.md`` in
``benchmarks/results/`` so the report can be committed. Nothing is asserted: benchmarks measure.
With ``--only``, the sections of the benchmarks run replace theirs in the existing ``RESULTS.md``
and every other section is kept as it was (its command and date say when it was measured).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "out"
RESULTS = ROOT / "benchmarks" / "RESULTS.md"
PICTURES = ROOT / "benchmarks" / "results"

# name -> (what it measures, arguments at the 2-core size, arguments at --full)
BENCHMARKS: dict[str, tuple[str, list[str], list[str]]] = {
    "synthetic_planar_speed": ("synthetic planar scene generation, samples/s", ["--n", "100"], []),
    "spine": ("DataLoader throughput per worker count, GG-CNN/GG-CNN2 forward and training step", ["--samples", "100", "--repeats", "3"], []),
    "planar_readers": ("Cornell / Jacquard reading + augmentation, samples/s", ["--n", "12", "--reps", "2"], []),
    "planar_latency": ("planar models: forward and full-pipeline latency, fast vs training path, GFLOP/s", ["--quick"], []),
    "planar_train": ("planar training steps (forward, loss, backward, Adam), fast vs plain path, GFLOP, fraction of the matmul ceiling",
                     ["--sizes", "96", "128", "--variants", "ablations", "--repeats", "3"], ["--sizes", "96", "128", "192"]),
    "planar_loop": ("GG-CNN predict_grasps in a closed loop, glibc's allocator vs retain_freed_memory()", ["--calls", "60"], []),
    "tog_scaling": ("TOG-v1 vs TOG-v2: time and memory of scoring N grasps, current vs original ops, training steps",
                    ["--repeats", "2", "--v1-budget", "20", "--threads", "1,2"], []),
    "viewplan_speed": ("Affordance-VP planning time per number of candidates", [], []),
    "good_descriptor": ("GOOD descriptor time per cloud", ["--reps", "5"], []),
    "sim_speed": ("PyBullet grasp execution, attempts per minute", ["--attempts", "2"], []),
    "sim_trials": ("simulated grasp trials, rebuild vs restore path: attempts per core-minute, outcomes agreeing", [], []),
}


def _machine() -> dict:
    info = {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count()}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu"] = line.split(":", 1)[1].strip()
                break
        mem = next(ln for ln in Path("/proc/meminfo").read_text().splitlines() if ln.startswith("MemTotal"))
        info["memory_gib"] = round(int(mem.split()[1]) / 2**20, 1)
    except (OSError, StopIteration):
        pass
    try:
        import torch

        info["torch"] = torch.__version__
        info["cuda"] = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "none"
    except ImportError:
        pass
    return info


def _fmt(v) -> str:
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, (list, tuple)) and len(v) <= 8 and all(not isinstance(x, (dict, list)) for x in v):
        return ", ".join(_fmt(x) for x in v)
    if isinstance(v, (dict, list)):
        return json.dumps(v)[:120]
    return str(v).replace("|", "/")


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def render(record, title: str = "") -> list[str]:
    """A JSON record -> Markdown: lists of dicts become tables (columns = the union of their keys,
    nested keys joined with dots), other values a key/value table."""
    lines: list[str] = []
    if isinstance(record, list):
        record = {"rows": record}
    scalars, tables = {}, {}
    for k, v in record.items():
        if isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            tables[k] = v
        elif isinstance(v, dict) and v and all(isinstance(x, dict) for x in v.values()) and len(v) > 1 \
                and all(not isinstance(y, dict) for x in v.values() for y in x.values()):
            tables[k] = [{"": name, **row} for name, row in v.items()]
        elif isinstance(v, dict) and any(isinstance(x, list) and x and all(isinstance(y, dict) for y in x) for x in _flatten(v).values()):
            for kk, vv in _flatten(v, k + ".").items():
                if isinstance(vv, list) and vv and all(isinstance(y, dict) for y in vv):
                    tables[kk] = vv
                else:
                    scalars[kk] = vv
        else:
            scalars.update(_flatten({k: v}))
    if scalars:
        lines += ["| key | value |", "|---|---|"] + [f"| {k} | {_fmt(v)} |" for k, v in scalars.items()] + [""]
    for name, rows in tables.items():
        flat = [_flatten(r) for r in rows]
        cols = list(dict.fromkeys(c for r in flat for c in r))
        lines += [f"**{name}**", "", "| " + " | ".join(c or "name" for c in cols) + " |", "|" + "---|" * len(cols)]
        lines += ["| " + " | ".join(_fmt(r.get(c, "")) for c in cols) + " |" for r in flat] + [""]
    return lines


def _planar_latency(rec: dict) -> list[str]:
    """One row per planar model and device: the figures the fast-inference targets are about."""
    lines = []
    for dev, models in rec.get("results", {}).items():
        ceiling = rec.get("ceiling_gflops", {}).get(dev)
        lines += [f"**{dev}** (matrix-product ceiling {_fmt(ceiling)} GFLOP/s; ms per image; fast / training path)", "",
                  "| model | GFLOP | floor ms | forward b1 | pipeline b1 | pipeline speed-up b1 | forward b16 | pipeline b16 | % of ceiling b16 (run) | % of ceiling b16 (side by side) |",
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for name, m in models.items():
            b1, b16 = m.get("batch1", {}), m.get("batch16", {})

            def pair(b, key):
                f, t = b.get("fast", {}).get(key), b.get("train", {}).get(key)
                return f"{_fmt(f)} / {_fmt(t)}" if f is not None else ""
            f1, t1 = b1.get("fast", {}).get("pipeline_ms_per_image"), b1.get("train", {}).get("pipeline_ms_per_image")
            frac = m.get("fraction_of_ceiling_b16_fast")
            beside = b16.get("fast", {}).get("fraction_of_ceiling_beside")
            lines.append(f"| {name} | {_fmt(m.get('gflop_per_image'))} | {_fmt(m.get('floor_ms'))} | "
                         f"{pair(b1, 'forward_ms_per_image')} | {pair(b1, 'pipeline_ms_per_image')} | "
                         f"{_fmt(t1 / f1) + '×' if f1 and t1 else ''} | {pair(b16, 'forward_ms_per_image')} | "
                         f"{pair(b16, 'pipeline_ms_per_image')} | {'' if frac is None else f'{100 * frac:.0f}%'} | "
                         f"{'' if beside is None else f'{100 * beside:.0f}%'} |")
        lines.append("")
        targets = rec.get("targets", {}).get(dev, {})
        if targets:
            lines += ["Targets:", ""] + [
                f"- {key}: **{'met' if t.get('met') else 'not met'}** ("
                + ", ".join(f"{k} {_fmt(v)}" for k, v in t.items() if k != "met") + ")" for key, t in targets.items()]
            lines.append("")
    return lines + ["Every figure (medians, GFLOP/s, FLOP counts) is in `benchmarks/out/planar_latency.json`.", ""]


def _planar_train(rec: dict) -> list[str]:
    """One row per planar model, flag combination and image size: ms per training step on both paths."""
    m = rec.get("machine", {})
    lines = [f"Batch {rec['rows'][0]['batch'] if rec.get('rows') else '?'}, {m.get('threads')} thread(s), median of "
             f"{rec.get('repeats')} steps per path, the two paths of a model timed one after the other; matrix-product "
             f"ceiling {_fmt(rec.get('ceiling_gflops'))} GFLOP/s; load average at the start {_fmt(m.get('load_average'))} "
             f"on {m.get('cpus')} CPUs.", "",
             "| model | px | plain ms | fast ms | speed-up | speed-up (paired) | GFLOP plain / fast | % of ceiling plain / fast | targets ms "
             "| convolutions, % of fast step | bound on speed-up |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rec.get("rows", []):
        lines.append(f"| {r['model']} | {r['size']} | {_fmt(r['plain_ms'])} | {_fmt(r['fast_ms'])} | {_fmt(r['ratio'])}× | "
                     f"{_fmt(r['ratio_paired'])}× | {_fmt(r['gflop_plain'])} / {_fmt(r['gflop_fast'])} | "
                     f"{100 * r['fraction_of_ceiling_plain']:.1f}% / {100 * r['fraction_of_ceiling_fast']:.1f}% | "
                     f"{_fmt(r['targets_ms'])} | "
                     + (f"{100 * r['conv_share_fast']:.0f}% | {_fmt(r['bound_ratio'])}× |" if "conv_share_fast" in r else "| |"))
    return lines + ["", "Convolutions: the share of a fast step's CPU time in oneDNN's convolution forward and backward "
                    "(torch.profiler); bound: plain ms / that time, the speed-up no path with those convolutions could pass.",
                    "", "Every figure is in `benchmarks/out/planar_train.json`.", ""]


def _tog_scaling(rec: dict) -> list[str]:
    lines = []
    names = {"tog_v1": "TOG-v1", "tog_v2": "TOG-v2"}
    for dev, res in rec.get("results", {}).items():
        cols = [k for m in ("tog_v1", "tog_v2") for k in (m, m + "_reference") if k in res]
        rows = {k: {r["n"]: r for r in res[k]} for k in cols}
        head = " | ".join(f"{names[k[:6]]}{' reference' if k.endswith('_reference') else ''} {u}" for k in cols
                          for u in ("ms (CPU ms)", "peak MB"))
        lines += [f"**{dev}** (current path and, beside it, the original torch ops: `reference_ops()`)", "",
                  f"| N grasps | {head} |", "|---:|" + "---:|" * (2 * len(cols))]
        for n in sorted({n for k in cols for n in rows[k]}):
            cells = []
            for k in cols:
                r = rows[k].get(n, {})
                cpu = f" ({_fmt(r['cpu_ms'])})" if r.get("cpu_ms") is not None else ""
                cells += [f"{_fmt(r.get('time_ms'))}{cpu}{' (extrapolated)' if r.get('extrapolated') else ''}", _fmt(r.get("peak_mem_mb"))]
            lines.append(f"| {n:,} | " + " | ".join(cells) + " |")
        summary = res.get("summary", {})
        if summary:
            lines += ["", "| path | t(N max) / t(1) | marginal µs per grasp | marginal CPU µs per grasp | between N |",
                      "|---|---:|---:|---:|---|"]
            for k in cols:
                sm = summary.get(k, {})
                lines.append(f"| {k} | {_fmt(sm.get('ratio_max_n_to_1'))} | {_fmt(sm.get('marginal_us_per_grasp'))} | "
                             f"{_fmt(sm.get('marginal_cpu_us_per_grasp'))} | "
                             f"{', '.join(f'{v:,}' for v in sm.get('marginal_between', []))} |")
        targets = res.get("targets", {})
        if targets:
            lines += ["", "TOG-v2 targets (current path):", ""] + [
                f"- {key}: {_fmt(t['value'])} (target {_fmt(t['target'])}): **{'met' if t['met'] else 'not met'}**"
                for key, t in targets.items()]
        r = res.get("v2_ratio_max_n_to_1")  # records written before the reference columns
        if r:
            lines += ["", f"TOG-v2 time at N = {r['n']:,} / at N = 1: {_fmt(r['ratio'])} (target {r['target']}: "
                      f"{'met' if r['met'] else 'not met'})."]
        train = rec.get("training", {}).get(dev)
        if train:
            lines += ["", "Training step (forward, loss, backward, AdamW):", "",
                      "| model | path | batch × grasps | ms/step | samples/s | CPU ms/step | speed-up |", "|---|---|---|---:|---:|---:|---:|"]
            for t in train:
                lines.append(f"| {t['model']} | {t['path']} | {t['batch']} × {t['grasps_per_sample']} | {_fmt(t['ms_per_step'])} | "
                             f"{_fmt(t['samples_per_s'])} | {_fmt(t.get('cpu_ms_per_step'))} | {_fmt(t.get('speedup_vs_reference', ''))} |")
        lines.append("")
    m = rec.get("machine", {})
    if "load_average" in m:
        lines += [f"Threads: {m.get('threads')}; load average at the start {_fmt(m['load_average'])}, at the end "
                  f"{_fmt(m.get('load_average_after'))} (on {m.get('cpus')} CPUs: read the ratios).", ""]
    return lines


# benchmarks whose records read better as one purpose-made table (the generic rendering otherwise)
SUMMARIES = {"planar_latency": _planar_latency, "planar_train": _planar_train, "tog_scaling": _tog_scaling}


def run(names: list[str], full: bool) -> list[dict]:
    runs = []
    for name in names:
        script = ROOT / "benchmarks" / f"{name}.py"
        what, quick_args, full_args = BENCHMARKS[name]
        if not script.is_file():
            runs.append({"name": name, "what": what, "skipped": f"{script.name} is not in this checkout"})
            continue
        args = full_args if full else quick_args
        cmd = [sys.executable, str(script.relative_to(ROOT)), *args]
        shown = " ".join([".venv/bin/python", *cmd[1:]])
        print(f"[bench] {shown}", flush=True)
        start = time.time()
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        wall = time.time() - start
        made = sorted(p for p in OUT.glob(f"{name}*") if p.stat().st_mtime >= start - 1) if OUT.is_dir() else []
        runs.append({"name": name, "what": what, "command": shown, "wall_s": wall, "rc": proc.returncode, "started": start,
                     "files": made, "log": (proc.stdout + proc.stderr)[-1500:]})
        print(f"[bench] {name}: exit {proc.returncode} in {wall:.0f} s", flush=True)
    return runs


def _summary_row(r: dict) -> str:
    return (f"| [{r['name']}](#{r['name']}) | {r['what']} | "
            f"{r.get('rc', 'skipped')} | {r.get('wall_s', 0):.0f} |")


def _section(r: dict) -> list[str]:
    lines = [f"## {r['name']}", "", r["what"] + ".", ""]
    if "skipped" in r:
        return lines + [f"Skipped: {r['skipped']}.", ""]
    lines += [f"Command: `{r['command']}` (exit {r['rc']}, {r['wall_s']:.0f} s, "
              f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime(r.get('started', time.time())))})", ""]
    if r["rc"] != 0:
        lines += ["It failed; the end of its output:", "", "```", r["log"].strip(), "```", ""]
    for f in r["files"]:
        if f.suffix == ".json":
            try:
                rec = json.loads(f.read_text())
                lines += SUMMARIES[r["name"]](rec) if r["name"] in SUMMARIES else render(rec)
            except (json.JSONDecodeError, AttributeError) as exc:
                lines += [f"`{f.name}` is not a JSON record ({exc}).", ""]
        elif f.suffix == ".png":
            PICTURES.mkdir(parents=True, exist_ok=True)
            shutil.copy2(f, PICTURES / f.name)
            lines += [f"![{f.stem}](results/{f.name})", ""]
    return lines


def _old_sections(text: str) -> tuple[dict[str, list[str]], dict[str, str], list[str]]:
    """An existing RESULTS.md -> (section lines per benchmark, summary row per benchmark, header
    lines up to the summary table)."""
    sections: dict[str, list[str]] = {}
    rows: dict[str, str] = {}
    lines = text.splitlines()
    head = lines[:next((i for i, ln in enumerate(lines) if ln == "## Summary"), len(lines))]
    current = None
    for ln in lines:
        if ln.startswith("## "):
            current = ln[3:].strip() if ln[3:].strip() in BENCHMARKS else None
            if current:
                sections[current] = []
        if current:
            sections[current].append(ln)
        for name in BENCHMARKS:
            if ln.startswith(f"| [{name}](#"):
                rows[name] = ln
    return sections, rows, head


def write_results(runs: list[dict], full: bool, merge: bool = False) -> Path:
    """Write RESULTS.md from ``runs``; with ``merge`` keep the sections of every benchmark not in
    ``runs`` from the existing file."""
    now = time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())
    ran = {r["name"]: r for r in runs}
    old_sections, old_rows, old_head = _old_sections(RESULTS.read_text()) if merge and RESULTS.is_file() else ({}, {}, [])
    if old_head:
        lines = [ln for ln in old_head if not ln.startswith("Refreshed ")]
        while lines and not lines[-1]:
            lines.pop()
        lines += ["", f"Refreshed on {now} with `benchmarks/run_all.py --only {' '.join(ran)}`; each section's "
                      "command line gives the date it was measured (sections without one are from the run above).", ""]
    else:
        m = _machine()
        lines = ["# GraspZoo benchmark results", "",
                 f"Produced by `make bench` (`benchmarks/run_all.py{' --full' if full else ''}`) on {now}. "
                 "Each script ran alone, one after another; "
                 "figures are what the scripts measured (see each script's docstring for the method). "
                 "Nothing is asserted.", "", "## Machine", "", "| | |", "|---|---|"]
        lines += [f"| {k} | {v} |" for k, v in m.items()] + [""]
    names = [n for n in BENCHMARKS if n in ran or n in old_sections]
    lines += ["## Summary", "", "| benchmark | measures | exit | wall (s) |", "|---|---|---:|---:|"]
    lines += [_summary_row(ran[n]) if n in ran else old_rows.get(n, f"| [{n}](#{n}) | {BENCHMARKS[n][0]} | | |")
              for n in names]
    lines.append("")
    for n in names:
        if n in ran:
            lines += _section(ran[n])
        else:
            sec = old_sections[n]
            while sec and not sec[-1]:
                sec = sec[:-1]
            lines += sec + [""]
    RESULTS.write_text("\n".join(lines) + "\n")
    return RESULTS


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="the scripts' default (larger) sizes, e.g. on a GPU machine")
    ap.add_argument("--only", nargs="+", choices=sorted(BENCHMARKS), help="run only these benchmarks")
    args = ap.parse_args(argv)
    runs = run(args.only or list(BENCHMARKS), args.full)
    print(f"[bench] wrote {write_results(runs, args.full, merge=bool(args.only))}")
    return 0 if all(r.get("rc", 0) == 0 for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
