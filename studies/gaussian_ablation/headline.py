"""The documentation's headline table of a published planar seed study, taken from its report.md so
that the pages' numbers are the report's: per row, test accuracy at IoU 0.25 / 0.45 and at
IoU 0.25 with 15° (mean ± sd over seeds, %), seeds converged, and the simulated success beside it
when the report has its simulation section.

With ``--verdicts`` it prints instead one line per claim of the report's claims table: the
claim, its verdict, the difference with its interval, the two-level p, the Holm-adjusted p and the
p of these trained networks, word for word as the report has them.

The pages (README.md, docs/*.md, the studies' README.md: :func:`pages`; today the planar ones sit in
docs/planar.md) hold both between markers, which tests/test_readme_verdicts.py checks against the
reports (:func:`blocks`, :func:`render`) and ``--write`` re-renders in place (``--check`` only says
which are stale, exit status 1):

    <!-- table from studies/gaussian_ablation/report.md: +GLFF=glff; GR-ConvNet (C = 16)=grconvnet -->
    ...the table...
    <!-- end -->
    <!-- verdicts from studies/gaussian_ablation/report.md -->
    ...one line per claim...
    <!-- end -->

Usage: python studies/gaussian_ablation/headline.py studies/gaussian_ablation/report.md [LABEL=ROW ...]
       python studies/gaussian_ablation/headline.py --verdicts studies/gaussian_ablation/report.md
       python studies/gaussian_ablation/headline.py --write|--check [PAGE ...]   (default: every page)
(LABEL=ROW renames a row, e.g. "+GLFF=glff", split at the last "="; rows are printed in the report's order).
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

#: a marked block: ``<!-- KIND from REPORT[: LABEL=ROW; ...] -->`` ... ``<!-- end -->``
BLOCK = re.compile(r"<!-- (table|verdicts) from (\S+?)(?:: (.*?))? -->\n(.*?)\n?<!-- end -->", re.S)
#: the repository root: a block's REPORT is a path from it
ROOT = Path(__file__).resolve().parents[2]


def pages(root: Path = ROOT) -> list[Path]:
    """The pages that may hold marked blocks: README.md, docs/*.md and the studies' README.md files."""
    found = [root / "README.md", *sorted((root / "docs").glob("*.md")), *sorted((root / "studies").glob("**/README.md"))]
    return [p for p in found if p.is_file()]


def section_table(text: str, heading: str) -> list[dict[str, str]]:
    """The first markdown table under ``## heading`` as dicts keyed by its header cells."""
    lines = text.splitlines()
    try:
        start = lines.index(f"## {heading}")
    except ValueError:
        return []
    rows, header = [], None
    for line in lines[start + 1:]:
        if line.startswith("## "):
            break
        if not line.startswith("|"):
            if header is not None:
                break
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if header is None:
            header = cells
        elif not set(cells[0]) <= set("-:"):
            rows.append(dict(zip(header, cells)))
    return rows


def mean_sd(cell: str) -> str:
    """``12.5 ± 17.7 [-146.3, 171.3]`` → ``12.5 ± 17.7`` (the interval stays in the report)."""
    return cell.split(" [")[0]


def parse_labels(args: list[str]) -> dict[str, str]:
    """``["+GLFF=glff", "GR-ConvNet (C = 16)=grconvnet"]`` -> ``{label: row}``; split at the last
    ``=`` (a row name has none, a label may)."""
    out = {}
    for a in args:
        label, eq, row = a.rpartition("=")
        if not eq or not label or not row:
            raise SystemExit(f"headline.py: expected LABEL=ROW, got {a!r}")
        out[label] = row
    return out


def headline(report: Path, labels: dict[str, str]) -> str:
    text = report.read_text()
    acc = section_table(text, "Test accuracy over seeds")
    if not acc:
        raise SystemExit(f"{report}: no 'Test accuracy over seeds' table (not a seed-study report?)")
    sim = {r["configuration"]: r for r in section_table(text, "Simulated grasp success")}
    names = {row: label for label, row in labels.items()}
    head = ["row", "seeds (converged)", "IoU 0.25", "IoU 0.45", "IoU 0.25, 15°"]
    if sim:
        head += ["sim. success", "rect. correct → sim. fail"]
    out = ["| " + " | ".join(head) + " |", "|---|---:|" + "---:|" * (len(head) - 2)]
    for r in acc:
        k = r["configuration"]
        cells = [names.get(k, k), f"{r['seeds']} ({r['converged']})", mean_sd(r["IoU 0.25"]), mean_sd(r["IoU 0.45"]),
                 mean_sd(r["IoU 0.25, 15°"])]
        if sim:
            s = sim.get(k, {})
            cells += [s.get("sim. success", "n/a"), s.get("rect. correct → sim. fail", "n/a")]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def verdicts(report: Path) -> str:
    """One line per claim of the report's claims table: ``- *claim* (a vs b, metric): **verdict**;
    a − b = d [lo, hi] points, p = .. (seeds and images), Holm p = ..; these networks: p = ..``."""
    text = report.read_text()
    claims = section_table(text, "Claims")
    if not claims:
        raise SystemExit(f"{report}: no 'Claims' table")
    if "Holm p" not in claims[0]:
        raise SystemExit(f"{report}: its claims table has no Holm p (a report of the item-only bootstrap: rebuild it)")
    level = next(k for k in ("p (seeds and images)", "p (seeds and instances)") if k in claims[0])
    out = []
    for c in claims:
        if not c.get("Holm p"):
            out.append(f"- *{c['claim']}* ({c['a']} vs {c['b']}, {c['metric']}): {c['verdict']}")
            continue
        out.append(f"- *{c['claim']}* ({c['a']} vs {c['b']}, {c['metric']}): **{c['verdict']}**; a − b = {c['a − b [95% CI]']}"
                   f"{' points' if level.endswith('images)') else ''}, p = {c[level]} (seeds and test items), "
                   f"Holm p = {c['Holm p']}; these networks: p = {c['p (these networks)']}")
    return "\n".join(out)


def render(kind: str, report: Path, labels: str | None = None) -> str:
    """A README block's text: the headline table (``labels`` ``"LABEL=ROW; ..."``) or the verdict lines."""
    report = Path(report)
    if kind == "verdicts":
        return verdicts(report)
    return headline(report, parse_labels([a.strip() for a in (labels or "").split(";") if a.strip()]))


def blocks(readme_text: str) -> list[tuple[str, str, str | None, str]]:
    """The marked blocks of a page: ``[(kind, report path, labels or None, text between the markers)]``."""
    return [(m.group(1), m.group(2), m.group(3), m.group(4)) for m in BLOCK.finditer(readme_text)]


def refresh(text: str, root: Path = ROOT) -> tuple[str, list[str]]:
    """``text`` with every marked block rendered again from its report, and the blocks that changed
    (``"KIND from REPORT"``)."""
    changed: list[str] = []

    def sub(m: re.Match) -> str:
        kind, report, labels, body = m.group(1), m.group(2), m.group(3), m.group(4)
        if not (root / report).is_file():
            raise SystemExit(f"a {kind} block names {report}, which does not exist")
        want = render(kind, root / report, labels)
        if body.strip() != want:
            changed.append(f"{kind} from {report}")
        head = m.group(0)[:m.start(4) - m.start(0)]
        return f"{head}{want}\n<!-- end -->"

    return BLOCK.sub(sub, text), changed


def write(paths: list[Path], check: bool = False, root: Path = ROOT) -> int:
    """Re-render the blocks of ``paths`` in place (``check``: only report the stale ones); returns
    the number of stale blocks."""
    stale = 0
    for path in paths:
        text = path.read_text()
        new, changed = refresh(text, root)
        for name in changed:
            print(f"{path}: {name}: {'stale' if check else 'rewritten'}")
        stale += len(changed)
        if changed and not check:
            path.write_text(new)
    return stale


if __name__ == "__main__":
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    if sys.argv[1] in ("--write", "--check"):
        stale = write([Path(a) for a in sys.argv[2:]] or pages(), check=sys.argv[1] == "--check")
        print(f"{stale} stale block(s)" if stale else "every block is its report's")
        raise SystemExit(1 if stale and sys.argv[1] == "--check" else 0)
    if sys.argv[1] == "--verdicts":
        print(verdicts(Path(sys.argv[2])))
    else:
        print(headline(Path(sys.argv[1]), parse_labels(sys.argv[2:])))
