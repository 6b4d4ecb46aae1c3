"""The README's headline tables and verdict lines of the planar studies are the reports' own.

Each such block of README.md (and of the studies' own README.md) sits between markers naming its
report (``<!-- table from studies/gaussian_ablation/report.md: LABEL=ROW; ... -->`` or
``<!-- verdicts from ... -->``, then ``<!-- end -->``); the text between them must be what
studies/gaussian_ablation/headline.py prints from that report, number for number and word for word.
"""
from pathlib import Path

import pytest

from conftest import load_study_script

ROOT = Path(__file__).resolve().parents[1]
#: every published planar seed study whose verdicts the top-level README states
REPORTS = ("studies/gaussian_ablation/report.md", "studies/gaussian_sigma/report.md",
           "studies/gaussian_sigma/against_the_ablation/report.md", "studies/angle_bins/report.md")
READMES = ("README.md", "studies/gaussian_ablation/README.md", "studies/gaussian_sigma/README.md", "studies/angle_bins/README.md")


@pytest.fixture(scope="module")
def headline():
    return load_study_script("studies/gaussian_ablation/headline.py", "readme_headline")


def test_the_readme_states_every_planar_study_s_verdicts_from_its_report(headline):
    found = {(kind, report) for kind, report, _, _ in headline.blocks((ROOT / "README.md").read_text())}
    missing = [r for r in REPORTS if ("verdicts", r) not in found]
    assert not missing, f"README.md has no '<!-- verdicts from REPORT -->' block for {missing}"
    assert ("table", "studies/gaussian_ablation/report.md") in found, "README.md: the ablation's headline table is not a marked block"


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
