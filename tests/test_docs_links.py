"""Every relative link of README.md and of the pages in docs/ points to a file or folder of the
repository, and a ``#anchor`` into a Markdown file to one of its headings (GitHub's anchors: the
heading lower-cased, punctuation dropped, spaces as hyphens, ``-1``, ``-2`` ... for repeats)."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = ["README.md", *sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md"))]
_LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_FENCE = re.compile(r"^\s{0,3}(`{3,}|~{3,})")


def prose(text: str) -> list[tuple[int, str]]:
    """``(line number, line)`` of ``text`` outside fenced code blocks, inline code spans blanked."""
    out, fence = [], None
    for n, line in enumerate(text.splitlines(), 1):
        m = _FENCE.match(line)
        if m:
            fence = None if fence and m.group(1).startswith(fence) else (fence or m.group(1)[:3])
            continue
        if fence is None:
            out.append((n, re.sub(r"(`+).+?\1", lambda c: " " * len(c.group(0)), line)))
    return out


def anchors(text: str) -> set[str]:
    """The anchors GitHub gives the headings of a Markdown text."""
    seen: dict[str, int] = {}
    out = set()
    for _, line in prose(text.replace("`", "")):
        m = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if not m:
            continue
        slug = re.sub(r"[^\w\- ]", "", m.group(1).strip().lower()).replace(" ", "-")
        k = seen.get(slug, 0)
        seen[slug] = k + 1
        out.add(slug if k == 0 else f"{slug}-{k}")
    return out


def broken_links(page: Path, root: Path = ROOT) -> list[str]:
    """The relative links of ``page`` that lead nowhere, as ``page:line: target (why)``."""
    bad = []
    text = page.read_text()
    for n, line in prose(text):
        for m in _LINK.finditer(line):
            target = m.group(1)
            if re.match(r"^[a-z][a-z0-9+.-]*:", target, re.I):      # http:, https:, mailto:
                continue
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page.resolve()
            where = f"{page.relative_to(root).as_posix()}:{n}: {target}"
            if not dest.exists():
                bad.append(f"{where} (no such file)")
            elif root.resolve() not in (dest, *dest.parents):
                bad.append(f"{where} (outside the repository)")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest.read_text()):
                bad.append(f"{where} (no heading with this anchor in {dest.name})")
    return bad


@pytest.mark.parametrize("page", PAGES)
def test_relative_links_lead_to_files_and_headings(page):
    bad = broken_links(ROOT / page)
    assert not bad, "links that lead nowhere:\n" + "\n".join(bad)


def test_the_readme_links_every_docs_page():
    text = (ROOT / "README.md").read_text()
    linked = {(ROOT / m.group(1).partition("#")[0]).resolve() for _, line in prose(text) for m in _LINK.finditer(line)}
    unlinked = [p for p in PAGES[1:] if (ROOT / p).resolve() not in linked]
    assert len(PAGES) > 5 and not unlinked, f"docs pages the README does not link: {unlinked}"


def test_a_broken_link_or_anchor_is_caught(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "a.md").write_text("# A page\n\n## Predict: `zoo predict` and export\n\n## Predict: `zoo predict` and export\n")
    page = tmp_path / "README.md"
    page.write_text("See [a](docs/a.md), [b](docs/a.md#predict-zoo-predict-and-export-1), [c](docs/missing.md),\n"
                    "[d](docs/a.md#nowhere), [e](#top), [f](https://example.org/x) and ![g](docs/).\n\n"
                    "```\n[h](not/a/link.md)\n```\n\n`[i](nor/this.md)`\n\n# Top\n")
    assert broken_links(page, tmp_path) == ["README.md:1: docs/missing.md (no such file)",
                                             "README.md:2: docs/a.md#nowhere (no heading with this anchor in a.md)"]
