"""What made a run: ``provenance.json`` in every run folder, and the comparison of two runs' records.

:func:`write` records, when a verb creates its run folder, the GraspZoo source the code was
imported from (the git commit of the checkout holding this package, whether its tracked files
differ from that commit, the SHA-256 of ``git diff HEAD`` and, up to :data:`MAX_DIFF` bytes, the
diff itself as ``provenance.diff``; the installed package version when the source is not a git
checkout), Python and the versions of the libraries that decide the numbers (:data:`PACKAGES`,
``null`` when absent), torch's thread counts and determinism settings, the thread variables of the
environment, the CPU model, GPUs, host name, command line and start time. It is cheap (each git
call has a :data:`GIT_TIMEOUT`) and never fails a run: a missing git, a timeout or an unwritable
file is one warning. A folder written to again (a resumed ``zoo fit``) keeps its first record and
appends the new one to its ``later`` list.

The rest compares records: :func:`commits_section` (the commits a study's trials ran at, for
``zoo sweep report``), :func:`compare_csv` and :func:`compare_values` (learning curves and final
figures of a run and its re-run, for ``zoo repro``) and :func:`side_by_side` (two records' commits
and versions).
"""
from __future__ import annotations

import csv
import datetime
import hashlib
import importlib.metadata
import json
import math
import os
import platform
import shlex
import shutil
import socket
import subprocess
import sys
import warnings
from pathlib import Path

import torch

__all__ = ["PROVENANCE", "DIFF", "PACKAGES", "MAX_DIFF", "GIT_TIMEOUT", "source_tree", "git_state", "collect", "write",
           "read", "commits_section", "Difference", "compare_csv", "compare_values", "side_by_side"]

PROVENANCE = "provenance.json"
DIFF = "provenance.diff"
MAX_DIFF = 64 * 1024           # bytes of ``git diff HEAD`` kept beside the record (its hash is always kept)
GIT_TIMEOUT = 10.0             # seconds per git call
#: the libraries whose versions are recorded: name in the record -> distributions that provide it (first found)
PACKAGES: dict[str, tuple[str, ...]] = {
    "torch": ("torch",), "lightning": ("lightning",), "numpy": ("numpy",), "torchvision": ("torchvision",),
    "torchmetrics": ("torchmetrics",), "scipy": ("scipy",),
    "opencv": ("opencv-python-headless", "opencv-python", "opencv-contrib-python-headless", "opencv-contrib-python"),
    "pybullet": ("pybullet",), "numba": ("numba",), "optuna": ("optuna",), "hydra-core": ("hydra-core",),
    "omegaconf": ("omegaconf",),
}
_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS", "CUBLAS_WORKSPACE_CONFIG",
        "CUDA_VISIBLE_DEVICES", "PYTHONHASHSEED")
_UNTRACKED_SHOWN = 50


def source_tree() -> Path:
    """The folder holding the ``zoo`` package the running code was imported from."""
    return Path(__file__).resolve().parents[1]


def _git(root: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", "-C", str(root), *args], capture_output=True, timeout=GIT_TIMEOUT, check=False)


def _package_version() -> str | None:
    try:
        return importlib.metadata.version("graspzoo")
    except importlib.metadata.PackageNotFoundError:
        return None


def git_state(root: Path | None = None) -> tuple[dict, bytes | None]:
    """``(state, diff)`` of the GraspZoo source at ``root`` (default :func:`source_tree`).

    ``state``: ``source`` (the folder), ``git`` (whether it is a git checkout holding this package),
    ``commit``, ``branch``, ``dirty`` (tracked files differ from the commit), ``diff_sha256`` and
    ``diff_bytes`` of ``git diff HEAD``, ``untracked`` (files git does not know, ignored ones aside; the
    first 50) and ``version`` (the installed ``graspzoo`` version). ``diff`` is the diff's bytes (or
    ``None``). Without git, outside a checkout or on a git error the git fields are ``None``; a missing
    or failing git is a warning, never an error.
    """
    root = Path(root) if root is not None else source_tree()
    state = {"source": str(root), "git": False, "commit": None, "branch": None, "dirty": None, "diff_sha256": None,
             "diff_bytes": None, "untracked": None, "version": _package_version()}
    if shutil.which("git") is None:
        warnings.warn("provenance: git is not installed; the run records the package version only", stacklevel=2)
        return state, None
    try:
        top = _git(root, "rev-parse", "--show-toplevel")
        if top.returncode != 0:
            return state, None                          # not a git checkout (an installed package)
        top_dir = Path(top.stdout.decode().strip())
        if top_dir.resolve() != root.resolve():         # a checkout above it: only if it tracks this package
            rel = (Path(__file__).resolve()).relative_to(top_dir.resolve())
            if not _git(top_dir, "ls-files", "--", str(rel)).stdout.strip():
                return state, None
        head = _git(top_dir, "rev-parse", "HEAD")
        if head.returncode != 0:
            return state, None                          # a repository without a commit
        branch = _git(top_dir, "rev-parse", "--abbrev-ref", "HEAD")
        diff = _git(top_dir, "diff", "HEAD", "--binary")
        untracked = _git(top_dir, "ls-files", "--others", "--exclude-standard")
    except (OSError, subprocess.TimeoutExpired, ValueError) as exc:
        warnings.warn(f"provenance: git failed in {root} ({type(exc).__name__}: {exc}); the commit is not recorded",
                      stacklevel=2)
        return state, None
    names = [n for n in untracked.stdout.decode(errors="replace").splitlines() if n]
    state.update(git=True, commit=head.stdout.decode().strip(), branch=branch.stdout.decode().strip() or None,
                 dirty=bool(diff.stdout), diff_sha256=hashlib.sha256(diff.stdout).hexdigest(), diff_bytes=len(diff.stdout),
                 untracked=names[:_UNTRACKED_SHOWN] + ([f"... {len(names) - _UNTRACKED_SHOWN} more"] if len(names) > _UNTRACKED_SHOWN else []))
    return state, diff.stdout


def _versions() -> dict:
    out = {}
    for name, dists in PACKAGES.items():
        out[name] = None
        for dist in dists:
            try:
                out[name] = importlib.metadata.version(dist)
                break
            except importlib.metadata.PackageNotFoundError:
                continue
    return out


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text(errors="replace").splitlines():
            if line.lower().startswith(("model name", "hardware", "cpu model")):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _gpus() -> list[str] | None:
    """GPU names from ``nvidia-smi`` (not from torch: that would start CUDA in a process that may fork)."""
    if shutil.which("nvidia-smi") is None:
        return None
    try:
        out = subprocess.run(["nvidia-smi", "--query-gpu=name", "--format=csv,noheader"], capture_output=True,
                             timeout=GIT_TIMEOUT, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return [ln.strip() for ln in out.stdout.decode(errors="replace").splitlines() if ln.strip()] if out.returncode == 0 else None


def collect(verb: str | None = None, argv: list[str] | None = None) -> tuple[dict, bytes | None]:
    """``(record, diff)``: what :func:`write` stores (see the module docstring) and the bytes of ``git diff HEAD``."""
    code, diff = git_state()
    argv = list(sys.argv if argv is None else argv)
    record = {
        "verb": verb,
        "start": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "code": code,
        "python": platform.python_version(),
        "packages": _versions(),
        "torch": {"threads": torch.get_num_threads(), "interop_threads": torch.get_num_interop_threads(),
                  "cuda": torch.version.cuda, "deterministic": torch.are_deterministic_algorithms_enabled(),
                  "cudnn_benchmark": bool(torch.backends.cudnn.benchmark)},
        "env": {k: os.environ.get(k) for k in _ENV},
        "cpu": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "gpus": _gpus(),
        "platform": platform.platform(),
        "hostname": socket.gethostname(),
        "cwd": os.getcwd(),
        "argv": argv,
        "command": shlex.join(argv),
    }
    return record, diff


def _is_rank_zero() -> bool:
    return os.environ.get("LOCAL_RANK", "0") == "0" and os.environ.get("NODE_RANK", "0") == "0"


def write(run_dir, verb: str | None = None, argv: list[str] | None = None) -> Path | None:
    """Write ``run_dir/provenance.json`` (and ``provenance.diff`` when the diff is small); returns its path.

    A folder that already holds a record keeps it and gets the new one appended to its ``later`` list
    (its diff as ``provenance-<n>.diff``). Only the first process of a distributed run writes. Never
    raises for an I/O or git problem: it warns and returns ``None``.
    """
    if not _is_rank_zero():
        return None
    run = Path(str(run_dir))
    path = run / PROVENANCE
    try:
        record, diff = collect(verb, argv)
        old = read(run)
        diff_name = DIFF if old is None else f"provenance-{len(old.get('later', [])) + 1}.diff"
        if diff and len(diff) <= MAX_DIFF:
            (run / diff_name).write_bytes(diff)
            record["code"]["diff_file"] = diff_name
        else:
            record["code"]["diff_file"] = None
        if old is not None:
            old.setdefault("later", []).append(record)
            record = old
        tmp = path.with_name(PROVENANCE + ".tmp")
        tmp.write_text(json.dumps(record, indent=2, default=str))
        tmp.replace(path)
    except (OSError, ValueError) as exc:
        warnings.warn(f"provenance: could not write {path} ({exc})", stacklevel=2)
        return None
    return path


def read(run_dir) -> dict | None:
    """The record of ``run_dir/provenance.json``, or ``None`` when the folder has none (or it is unreadable)."""
    path = Path(str(run_dir)) / PROVENANCE
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def _commit_label(record: dict | None) -> str:
    """``abc1234``, ``abc1234+dirty(sha 9f0e1d2c)``, ``version 0.1.0`` or ``unrecorded``."""
    if record is None:
        return "unrecorded"
    code = record.get("code") or {}
    if code.get("commit"):
        label = str(code["commit"])[:10]
        if code.get("dirty"):
            label += f"+dirty(diff {str(code.get('diff_sha256') or '')[:8]})"
        return label
    return f"version {code.get('version')}" if code.get("version") else "unrecorded"


def _ranges(numbers: list[int]) -> str:
    numbers = sorted(numbers)
    parts, start = [], None
    for i, n in enumerate(numbers):
        if start is None:
            start = n
        if i + 1 == len(numbers) or numbers[i + 1] != n + 1:
            parts.append(str(start) if start == n else f"{start}-{n}")
            start = None
    return ", ".join(parts)


def commits_section(run_dirs: dict[int, str | None]) -> tuple[list[str], str, str | None]:
    """The code a study's trials ran at, from each trial's ``provenance.json``: ``(report lines, summary, warning)``.

    ``run_dirs`` maps trial numbers to their run folders. The lines are a Markdown section listing each
    commit (with a dirty tree's diff hash) and the trials that ran at it; ``summary`` says the same on
    one line; ``warning`` is one line when the trials ran at more than one code state, else ``None``.
    A later record of a resumed trial at other code counts too: the trial is listed under each code
    state it ran at. Trials without a record are listed as ``unrecorded``.
    """
    by_label: dict[str, list[int]] = {}
    for number, run in run_dirs.items():
        record = read(run) if run else None
        labels = [_commit_label(record)]
        if record is not None:
            labels += [_commit_label(later) for later in record.get("later", [])]
        for label in dict.fromkeys(labels):
            by_label.setdefault(label, []).append(number)
    if not by_label:
        return [], "no trials", None
    lines = ["## Code", "", "| code (commit) | trials |", "|---|---|"]
    lines += [f"| `{label}` | {_ranges(numbers)} |" for label, numbers in by_label.items()]
    known = [label for label in by_label if label != "unrecorded"]
    warning = None
    if len(known) > 1:
        warning = (f"the trials ran at {len(known)} code states: "
                   + "; ".join(f"{label} (trials {_ranges(by_label[label])})" for label in known)
                   + ": their figures may not be comparable")
        lines += ["", f"**Warning:** {warning}."]
    if "unrecorded" in by_label:
        lines += ["", f"Trials {_ranges(by_label['unrecorded'])} have no provenance.json (run before it was recorded, "
                      "or their run folder is gone)."]
    summary = "trials ran at " + "; ".join(f"{label} (trials {_ranges(numbers)})" for label, numbers in by_label.items())
    return lines + [""], summary, warning


class Difference(dict):
    """Where two records first differ: ``where`` (file), ``row``, ``epoch``, ``step``, ``key``, ``recorded``, ``new``."""

    def line(self) -> str:
        at = []
        if self.get("epoch") not in (None, ""):
            at.append(f"epoch {self['epoch']}")
        if self.get("step") not in (None, ""):
            at.append(f"step {self['step']}")
        if self.get("row") is not None:
            at.append(f"row {self['row']}")
        where = f" at {', '.join(at)}" if at else ""
        return f"{self['where']}: first difference{where}, {self['key']}: recorded {self['recorded']}, new {self['new']}"


def _read_csv(path: Path) -> tuple[list[str], list[dict]]:
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames or []), list(reader)


def _epoch_of(row: dict) -> int | None:
    try:
        return int(row.get("epoch") or "")
    except ValueError:
        return None


def compare_csv(recorded: Path, new: Path, where: str, ignore: tuple[str, ...] = (),
                epochs: int | None = None) -> Difference | None:
    """The first cell (in file order: row by row, columns in the recorded header's order) that differs
    between two CSV files, as text (bit for bit), or ``None`` when they are identical; columns in
    ``ignore`` are skipped, a column only one file has is a difference, and so is a missing file or row.

    ``epochs=K``: only the rows whose ``epoch`` is below ``K`` are compared (a re-run stopped after its
    first ``K`` epochs); a column only one file has then differs only where it holds a value in those
    rows (a metric first logged later, such as a test figure, is no difference)."""
    recorded, new = Path(recorded), Path(new)
    if not recorded.is_file() or not new.is_file():
        return Difference(where=where, row=None, epoch=None, step=None, key="file",
                          recorded="present" if recorded.is_file() else "absent", new="present" if new.is_file() else "absent")
    keys_a, rows_a = _read_csv(recorded)
    keys_b, rows_b = _read_csv(new)
    def kept(rows: list[dict]) -> list[tuple[int, dict]]:
        return [(i, r) for i, r in enumerate(rows) if epochs is None or (_epoch_of(r) is not None and _epoch_of(r) < epochs)]

    kept_a, kept_b = kept(rows_a), kept(rows_b)
    missing = "" if epochs is not None else "(no column)"
    keys = [k for k in keys_a if k not in ignore] + [k for k in keys_b if k not in keys_a and k not in ignore]
    for i in range(max(len(kept_a), len(kept_b))):
        ia, a = kept_a[i] if i < len(kept_a) else (None, None)
        ib, b = kept_b[i] if i < len(kept_b) else (None, None)
        ref = a or b
        if a is None or b is None:
            return Difference(where=where, row=(ia if a is not None else ib) + 1, epoch=ref.get("epoch"), step=ref.get("step"),
                              key="(row)", recorded="absent" if a is None else "present", new="absent" if b is None else "present")
        for k in keys:
            va, vb = a.get(k, missing), b.get(k, missing)
            if va != vb:
                return Difference(where=where, row=ia + 1, epoch=a.get("epoch"), step=a.get("step"), key=k,
                                  recorded=va if k in a else "(no column)", new=vb if k in b else "(no column)")
    return None


def _flat(tree, prefix: str = "") -> dict:
    if isinstance(tree, dict):
        out = {}
        for k, v in tree.items():
            out.update(_flat(v, f"{prefix}{k}." if not isinstance(v, dict) or v else f"{prefix}{k}"))
        return out
    return {prefix.rstrip("."): tree}


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b and type(a) is type(b)


def compare_values(recorded: dict, new: dict, where: str, ignore: tuple[str, ...] = ()) -> Difference | None:
    """The first leaf (dotted key, in the recorded order) that differs between two nested dicts
    (exactly: 0.1 and 0.1000001 differ; NaN equals NaN), or ``None``; keys in ``ignore`` (and below them) are skipped."""
    a, b = _flat(recorded), _flat(new)
    for k in list(a) + [k for k in b if k not in a]:
        if any(k == i or k.startswith(i + ".") for i in ignore):
            continue
        va, vb = a.get(k, "(absent)"), b.get(k, "(absent)")
        if not _same(va, vb):
            return Difference(where=where, row=None, epoch=None, step=None, key=k, recorded=va, new=vb)
    return None


def side_by_side(recorded: dict | None, new: dict | None) -> list[tuple[str, str, str, bool]]:
    """``(field, recorded, new, differs)`` rows of two records: code (commit, dirty tree and its diff hash,
    version), Python, each library of :data:`PACKAGES`, torch threads, the thread variables, CPU, GPUs, host."""
    def fields(r: dict | None) -> dict:
        r = r or {}
        code, t = r.get("code") or {}, r.get("torch") or {}
        out = {"commit": code.get("commit"), "dirty": code.get("dirty"), "diff sha256": (code.get("diff_sha256") or "")[:16] or None,
               "graspzoo": code.get("version"), "python": r.get("python")}
        out.update({k: (r.get("packages") or {}).get(k) for k in PACKAGES})
        out.update({"torch threads": t.get("threads"), "torch interop threads": t.get("interop_threads"),
                    "cuda": t.get("cuda")})
        out.update({k: (r.get("env") or {}).get(k) for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")})
        out.update({"cpu": r.get("cpu"), "gpus": ", ".join(r.get("gpus") or []) or None, "hostname": r.get("hostname")})
        return out

    a, b = fields(recorded), fields(new)

    def shown(record, values, key) -> str:
        if record is None:
            return "(unrecorded)"
        return "null" if values.get(key) is None else str(values[key])

    return [(k, shown(recorded, a, k), shown(new, b, k), recorded is None or new is None or a.get(k) != b.get(k))
            for k in a]
