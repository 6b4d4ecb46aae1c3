"""The documentation's headline tables and verdict lines of the planar studies are the reports' own.

Each such block of README.md, of the pages of docs/ (the planar ones: docs/planar.md) and of the
studies' own README.md sits between markers naming its report (``<!-- table from studies/gaussian_ablation/report.md: LABEL=ROW; ... -->`` or
``<!-- verdicts from ... -->``, then ``<!-- end -->``); the text between them must be what
studies/gaussian_ablation/headline.py prints from that report, number for number and word for word.
"""
from pathlib import Path

import pytest

from conftest import load_study_script

ROOT = Path(__file__).resolve().parents[1]
#: every published planar seed study whose verdicts the README or a docs page states
REPORTS = ("studies/gaussian_ablation/report.md", "studies/gaussian_sigma/report.md",
           "studies/gaussian_sigma/against_the_ablation/report.md", "studies/angle_bins/report.md")
#: the README and the docs pages (where the planar studies' results are stated)
DOCS = ("README.md", *sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md")))
READMES = (*DOCS, "studies/gaussian_ablation/README.md", "studies/gaussian_sigma/README.md", "studies/angle_bins/README.md")


@pytest.fixture(scope="module")
def headline():
    return load_study_script("studies/gaussian_ablation/headline.py", "readme_headline")


def test_the_docs_state_every_planar_study_s_verdicts_from_its_report(headline):
    assert "docs/planar.md" in DOCS
    found = {(kind, report) for page in DOCS for kind, report, _, _ in headline.blocks((ROOT / page).read_text())}
    missing = [r for r in REPORTS if ("verdicts", r) not in found]
    assert not missing, f"neither README.md nor docs/*.md has a '<!-- verdicts from REPORT -->' block for {missing}"
    assert ("table", "studies/gaussian_ablation/report.md") in found, \
        "README.md / docs/*.md: the ablation's headline table is not a marked block"
    assert {p.relative_to(ROOT).as_posix() for p in headline.pages()} >= set(READMES), "headline.py --write misses a page"


def test_write_renders_stale_blocks_in_place_and_check_reports_them(headline, tmp_path):
    (tmp_path / "docs").mkdir()
    report = ROOT / "studies/gaussian_ablation/report.md"
    good = headline.render("verdicts", report)
    page = tmp_path / "docs" / "page.md"
    page.write_text(f"# Page\n\n<!-- verdicts from {report} -->\nold line\n<!-- end -->\n\nafter\n")
    assert headline.write([page], check=True) == 1 and "old line" in page.read_text()   # --check writes nothing
    assert headline.write([page]) == 1
    assert page.read_text() == f"# Page\n\n<!-- verdicts from {report} -->\n{good}\n<!-- end -->\n\nafter\n"
    assert headline.write([page], check=True) == 0
    assert [p.name for p in headline.pages(tmp_path)] == ["page.md"]


@pytest.mark.parametrize("readme", READMES)
def test_marked_blocks_equal_what_their_report_gives(headline, readme):
    text = (ROOT / readme).read_text()
    for kind, report, labels, body in headline.blocks(text):
        assert (ROOT / report).is_file(), f"{readme}: a block names {report}, which does not exist"
        want = headline.render(kind, ROOT / report, labels)
        assert body.strip() == want, (f"{readme}: the {kind} block of {report} differs from the report; "
                                      f"print it with studies/gaussian_ablation/headline.py")


def test_a_changed_number_or_verdict_word_is_caught(headline, tmp_path):
    report = ROOT / "studies/gaussian_ablation/report.md"
    good = headline.render("verdicts", report)
    line = good.splitlines()[0]
    word = next(w for w in ("not shown", "supported", "contradicted") if w in line)
    other = "supported" if word != "supported" else "not shown"
    for bad in (good.replace(line, line.replace(word, other), 1), good.replace(line, line.replace("Holm p = ", "Holm p = 0", 1), 1)):
        assert bad != good
        readme = f"<!-- verdicts from studies/gaussian_ablation/report.md -->\n{bad}\n<!-- end -->\n"
        ((kind, rep, labels, body),) = headline.blocks(readme)
        assert body.strip() != headline.render(kind, ROOT / rep, labels)
