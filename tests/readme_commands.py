"""The shell commands a Markdown file shows, and a runner that executes them as a user would.

:func:`extract` reads every fenced code block (``bash``/``sh``/``shell``/``console`` or no
language), every indented (4-space) code block and every inline code span, and returns each
command once, in a normal form: a leading ``$ `` prompt and trailing ``# comments`` removed,
backslash continuations joined, ``a && b`` split into ``a`` then ``b``, a ``for V in w1 w2; do
... done`` loop expanded into one command per word, and runs of blanks collapsed. A command is a
line that starts (after optional ``VAR=value`` assignments) with ``make``, ``python -m zoo``,
``python benchmarks/...``, ``zoo`` or the same under ``.venv/bin/``. Lines printed after a
``$ command`` line are that command's expected output.

Anything else in a shell block (a line that is neither a command, a comment, loop syntax nor
expected output) is reported as a problem, so that a README that gains a new kind of command
makes the test that uses this module fail instead of skipping it silently. An indented block
without any command is accepted only as a file listing (each line's first word a path).
Inline spans are commands only when they start like one and give more than the bare verb
(```zoo test``` names a verb; ```zoo test ckpt=BEST data=synthetic_tog``` is a command).

:class:`Workspace` runs commands with ``bash -c`` in a scratch directory with ``python``,
``python3``, ``zoo``, ``make`` and ``.venv/bin/python`` resolving to the interpreter running the
tests and the repository's code (``PYTHONPATH``), so the text runs exactly as written.
"""
from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SHELL_LANGS = {"", "bash", "sh", "shell", "console", "zsh"}
_VENV = r"(?:\.venv/bin/)?"
COMMAND = re.compile(
    r"^(?:[A-Za-z_][A-Za-z0-9_]*=\S*\s+)*"
    rf"(?:make(?:\s|$)|{_VENV}python3?\s+(?:-m\s+zoo(?:\s|$)|benchmarks/)|{_VENV}zoo(?:\s|$))")
# the words that invoke GraspZoo's CLI, for telling a bare verb mention (`zoo test`) from a command
_ZOO = re.compile(rf"^(?:[A-Za-z_][A-Za-z0-9_]*=\S*\s+)*(?:{_VENV}python3?\s+-m\s+zoo|{_VENV}zoo)(?:\s+|$)")
_FENCE = re.compile(r"^(\s{0,3})(`{3,}|~{3,})\s*([\w+-]*)")
_LOOP = re.compile(r"^for\s+([A-Za-z_]\w*)\s+in\s+(.*?)\s*;\s*do(?:\s+(.*))?$")


@dataclass
class Command:
    text: str
    where: list[str] = field(default_factory=list)      # "README.md:54 (fenced block)", ...
    expect: list[str] = field(default_factory=list)     # output lines shown after a `$ command`
    code: list[str] = field(default_factory=list)       # a python block's lines


@dataclass
class Block:
    kind: str          # fenced | indented
    lang: str
    line: int          # 1-based line of the first content line
    lines: list[str]


def strip_comment(line: str) -> str:
    """``line`` without a trailing shell comment (``#`` starting a word outside quotes)."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            if ch == quote:
                quote = None
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i].rstrip()
    return line.rstrip()


def split_chain(text: str) -> list[str]:
    """``a && b && c`` -> ``[a, b, c]`` (outside quotes)."""
    parts, quote, start, i = [], None, 0, 0
    while i < len(text):
        ch = text[i]
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif text.startswith("&&", i):
            parts.append(text[start:i])
            start = i + 2
            i += 1
        i += 1
    parts.append(text[start:])
    return [normal(p) for p in parts if p.strip()]


def normal(text: str) -> str:
    return re.sub(r"\s+", " ", text).strip()


def _logical(lines: list[tuple[int, str]]) -> list[tuple[int, str]]:
    """Join backslash continuations; keeps the number of the first physical line."""
    out: list[tuple[int, str]] = []
    pending: tuple[int, str] | None = None
    for n, raw in lines:
        text = raw.rstrip()
        if pending is not None:
            n, text = pending[0], pending[1] + " " + text.strip()
            pending = None
        if text.endswith("\\") and not text.endswith("\\\\"):
            pending = (n, text[:-1].rstrip())
            continue
        out.append((n, text))
    if pending is not None:
        out.append(pending)
    return out


def _substitute(text: str, var: str, word: str) -> str:
    return re.sub(rf"\$(?:\{{{var}\}}|{var}\b)", word, text)


def _expand_loops(lines: list[tuple[int, str]], problems: list[str], origin: str) -> list[tuple[int, str]]:
    """``for V in words; do`` ... ``done`` (one or several lines) -> the body once per word."""
    out, i = [], 0
    while i < len(lines):
        n, text = lines[i]
        m = _LOOP.match(strip_comment(text).strip())
        if not m:
            out.append((n, text))
            i += 1
            continue
        var, words, rest = m.group(1), m.group(2).split(), (m.group(3) or "").strip()
        body: list[tuple[int, str]] = []
        if rest:                                   # one line: for v in a b; do cmd $v; done
            inner = re.sub(r";?\s*done\s*$", "", rest)
            if inner == rest:
                problems.append(f"{origin}:{n}: a one-line for loop without 'done'")
            body = [(n, part) for part in re.split(r"\s*;\s*", inner) if part.strip()]
            i += 1
        else:
            i += 1
            while i < len(lines) and strip_comment(lines[i][1]).strip() != "done":
                body.append(lines[i])
                i += 1
            if i == len(lines):
                problems.append(f"{origin}:{n}: for loop without 'done'")
            i += 1
        for word in words:
            out.extend((bn, _substitute(bt, var, word)) for bn, bt in body)
    return out


def blocks(markdown: str) -> tuple[list[Block], list[tuple[int, str]]]:
    """Code blocks, and the prose outside them as ``(line, text)`` paragraphs."""
    lines = markdown.splitlines()
    found: list[Block] = []
    prose: list[tuple[int, str]] = []
    para: list[tuple[int, str]] = []

    def flush():
        if para:
            prose.append((para[0][0], "\n".join(t for _, t in para)))
            para.clear()

    i, prev_blank = 0, True
    while i < len(lines):
        line = lines[i]
        m = _FENCE.match(line)
        if m:
            flush()
            fence, lang, start = m.group(2), m.group(3).lower(), i + 1
            i += 1
            body = []
            while i < len(lines) and not lines[i].strip().startswith(fence[0] * len(fence)):
                body.append(lines[i])
                i += 1
            found.append(Block("fenced", lang, start + 1, body))
            i += 1
            prev_blank = True
            continue
        if prev_blank and (line.startswith("    ") or line.startswith("\t")) and line.strip():
            flush()
            start, body = i, []
            while i < len(lines) and (lines[i].startswith("    ") or lines[i].startswith("\t") or not lines[i].strip()):
                if not lines[i].strip() and not any(ln.strip() and (ln.startswith("    ") or ln.startswith("\t"))
                                                    for ln in lines[i + 1:i + 2]):
                    break
                body.append(lines[i][4:] if lines[i].startswith("    ") else lines[i][1:])
                i += 1
            found.append(Block("indented", "", start + 1, body))
            prev_blank = False
            continue
        if line.strip():
            para.append((i + 1, line))
        else:
            flush()
        prev_blank = not line.strip()
        i += 1
    flush()
    return found, prose


def _is_listing(lines: list[str]) -> bool:
    words = [ln.split()[0] for ln in lines if ln.strip()]
    return bool(words) and all("/" in w and "=" not in w for w in words)


def extract(markdown: str, origin: str = "README.md") -> tuple[dict[str, Command], list[str]]:
    """Every command of ``markdown`` -> ``({text: Command}, problems)`` (see the module docstring).

    Python code blocks are returned too, under the key ``"python block: <first line>"``, their
    lines in ``Command.code`` (so that a caller can run them).
    """
    commands: dict[str, Command] = {}
    problems: list[str] = []

    def add(text: str, where: str) -> Command:
        cmd = commands.setdefault(text, Command(text))
        cmd.where.append(where)
        return cmd

    found, prose = blocks(markdown)
    for b in found:
        if b.kind == "fenced" and b.lang in ("python", "py"):
            first = next((ln.strip() for ln in b.lines if ln.strip()), "")
            add(f"python block: {first}", f"{origin}:{b.line} (python block)").code = list(b.lines)
            continue
        if b.kind == "fenced" and b.lang not in SHELL_LANGS:
            continue
        where = f"{origin}:{{}} ({b.kind} block)"
        numbered = _logical([(b.line + k, ln) for k, ln in enumerate(b.lines)])
        numbered = _expand_loops(numbered, problems, origin)
        if b.kind == "indented" and not any(COMMAND.match(strip_comment(t).strip().removeprefix("$ ")) for _, t in numbered):
            if not _is_listing(b.lines):
                problems.append(f"{origin}:{b.line}: an indented block that is neither commands nor a file listing: "
                                f"{b.lines[0].strip()!r}")
            continue
        shown: list[Command] = []          # the commands of the last `$ ` line, collecting output
        for n, raw in numbered:
            stripped = raw.strip()
            if not stripped:
                continue
            if shown and not stripped.startswith("$ "):
                shown[-1].expect.append(stripped)
                continue
            prompt = stripped.startswith("$ ")
            text = strip_comment(stripped[2:] if prompt else stripped)
            if not text:
                continue                              # a comment line
            parts = split_chain(text)
            if not parts or not all(COMMAND.match(p) for p in parts):
                problems.append(f"{origin}:{n}: {stripped!r} in a code block is not a command this test knows")
                shown = []
                continue
            cmds = [add(p, where.format(n)) for p in parts]
            shown = cmds if prompt else []
    for start, para in prose:
        for m in re.finditer(r"(`+)(.+?)\1", para, re.S):
            span = normal(m.group(2)).removeprefix("$ ")
            parts = split_chain(span)
            if not parts or not COMMAND.match(parts[0]):
                continue
            line = start + para.count("\n", 0, m.start())
            for p in parts:
                if not COMMAND.match(p):
                    continue
                z = _ZOO.match(p)
                if z and len(p[z.end():].split()) <= 1:
                    continue                          # `zoo test`: the name of a verb
                add(p, f"{origin}:{line} (inline)")
    return commands, problems


# -- running ---------------------------------------------------------------------------------------------
@dataclass
class Result:
    text: str
    rc: int
    output: str
    seconds: float
    new_runs: list[Path]          # run directories (with fit_summary.json) the command created

    def tail(self, n: int = 20) -> str:
        return "\n".join(self.output.splitlines()[-n:])


def _shim(path: Path, body: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("#!/bin/sh\n" + body + "\n")
    path.chmod(0o755)


def make_bin(bin_dir: Path) -> Path:
    """``python``/``python3``/``zoo``/``make`` for the commands: this interpreter, this repository."""
    py = sys.executable
    _shim(bin_dir / "python", f'exec "{py}" "$@"')
    _shim(bin_dir / "python3", f'exec "{py}" "$@"')
    script = Path(py).with_name("zoo")
    _shim(bin_dir / "zoo", f'exec "{script}" "$@"' if script.is_file() else f'exec "{py}" -m zoo "$@"')
    real_make = shutil.which("make")
    if real_make:
        # the repository's Makefile in the scratch directory; its .venv is the shim below, already set up
        _shim(bin_dir / "make", f'exec "{real_make}" -f "{REPO / "Makefile"}" -o .venv/.graspzoo-installed "$@"')
    return bin_dir


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass


class Workspace:
    """A scratch working directory; ``run`` executes a command line there with ``bash -c``."""

    def __init__(self, cwd: Path, bin_dir: Path):
        self.cwd = cwd
        self.bin_dir = bin_dir
        self.results: dict[str, Result] = {}
        cwd.mkdir(parents=True, exist_ok=True)
        _shim(cwd / ".venv" / "bin" / "python", f'exec "{sys.executable}" "$@"')
        (cwd / ".venv" / ".graspzoo-installed").touch()

    def copy_from_repo(self, *names: str) -> None:
        for name in names:
            src, dst = REPO / name, self.cwd / name
            if dst.exists():
                continue
            if src.is_dir():
                shutil.copytree(src, dst, ignore=shutil.ignore_patterns("out", "runs", "reports", "*.db", "*.journal", "__pycache__"))
            else:
                shutil.copy2(src, dst)

    def env(self, extra: dict | None = None) -> dict:
        env = {**os.environ, "PATH": f"{self.bin_dir}{os.pathsep}{os.environ.get('PATH', '')}",
               "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH", "")) if p),
               "PYTHONUNBUFFERED": "1", "MPLBACKEND": "Agg"}
        env.setdefault("OMP_NUM_THREADS", "1")
        env.setdefault("WANDB_MODE", "disabled")
        env.update(extra or {})
        return env

    def runs(self) -> set[Path]:
        return {p.parent for p in self.cwd.glob("**/fit_summary.json")}

    def run(self, text: str, timeout: float = 600, env: dict | None = None) -> Result:
        before = self.runs()
        t0 = time.monotonic()
        # a session of its own, so that a timeout (or an interrupted test) ends every process it started
        proc = subprocess.Popen(["bash", "-c", text], cwd=self.cwd, env=self.env(env), stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, start_new_session=True)
        try:
            out, _ = proc.communicate(timeout=timeout)
            rc = proc.returncode
        except subprocess.TimeoutExpired:
            _kill_group(proc)
            out, _ = proc.communicate()
            rc, out = -9, (out or "") + f"\n[timed out after {timeout:.0f} s]"
        except BaseException:
            _kill_group(proc)
            proc.wait()
            raise
        new = sorted(self.runs() - before, key=lambda p: p.stat().st_mtime)
        return Result(text, rc, out, time.monotonic() - t0, new)
