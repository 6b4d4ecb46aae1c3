"""The README's headline table of a published planar seed study, taken from its report.md so
that the README's numbers are the report's: per row, test accuracy at IoU 0.25 / 0.45 and at
IoU 0.25 with 15° (mean ± sd over seeds, %), seeds converged, and the simulated success beside it
when the report has its simulation section.

Usage: python studies/gaussian_ablation/headline.py studies/gaussian_ablation/report.md [LABEL=ROW ...]
(LABEL=ROW renames a row, e.g. "+GLFF=glff", split at the last "="; rows are printed in the report's order).
"""
from __future__ import annotations

import sys
from pathlib import Path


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


if __name__ == "__main__":
    if len(sys.argv) < 2:
        raise SystemExit(__doc__)
    print(headline(Path(sys.argv[1]), parse_labels(sys.argv[2:])))
