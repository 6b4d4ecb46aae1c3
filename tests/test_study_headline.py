"""studies/gaussian_ablation/headline.py: the headline table (of docs/planar.md) read from a study's report.md."""
import pytest

from conftest import load_study_script

REPORT = """# Study x

## Test accuracy over seeds

Test accuracy (%) ...

| configuration | seeds | converged | IoU 0.25 | IoU 0.30 | IoU 0.35 | IoU 0.40 | IoU 0.45 | IoU 0.25, 15° |
|---|---:|---:|---:|---:|---:|---:|---:|---:|
| baseline | 3 | 3/3 | 80.1 ± 1.0 [77.6, 82.6] | 1 | 1 | 1 | 60.2 ± 2.0 [55.2, 65.2] | 70.0 ± 0.5 [68.8, 71.2] |
| glff | 2 | 1/2 | 81.0 ± 0.0 [81.0, 81.0] | 1 | 1 | 1 | 61.0 ± 0.0 [61.0, 61.0] | 71.0 ± 0.0 [71.0, 71.0] |

Not converged: trial 4.

## Simulated grasp success

| configuration | seeds | scenes | rectangle acc. | sim. success | geometric pass | FP: sim. fail | FP: geometry fail | rect. correct → sim. fail |
|---|---:|---:|---:|---:|---:|---:|---:|---:|
| glff | 2 | 60 | 50.0 ± 1.0 | 40.0 ± 2.0 | 45.0 | 10.0 | 5.0 | 3/30 |

## Curves
"""


@pytest.fixture(scope="module")
def headline():
    return load_study_script("studies/gaussian_ablation/headline.py", "ablation_headline")


def test_headline_takes_the_reports_numbers_and_renames_rows(headline, tmp_path):
    p = tmp_path / "report.md"
    p.write_text(REPORT)
    lines = headline.headline(p, {"+GLFF": "glff"}).splitlines()
    assert lines[0] == "| row | seeds (converged) | IoU 0.25 | IoU 0.45 | IoU 0.25, 15° | sim. success | rect. correct → sim. fail |"
    assert lines[2] == "| baseline | 3 (3/3) | 80.1 ± 1.0 | 60.2 ± 2.0 | 70.0 ± 0.5 | n/a | n/a |"
    assert lines[3] == "| +GLFF | 2 (1/2) | 81.0 ± 0.0 | 61.0 ± 0.0 | 71.0 ± 0.0 | 40.0 ± 2.0 | 3/30 |"
    assert len(lines) == 4


def test_headline_without_simulation_and_of_a_report_without_the_table(headline, tmp_path):
    p = tmp_path / "report.md"
    p.write_text(REPORT.split("## Simulated")[0])
    lines = headline.headline(p, {}).splitlines()
    assert "sim. success" not in lines[0] and lines[2].startswith("| baseline | 3 (3/3) | 80.1 ± 1.0 |")
    p.write_text("# nothing\n")
    with pytest.raises(SystemExit, match="no 'Test accuracy over seeds' table"):
        headline.headline(p, {})


def test_labels_may_hold_an_equals_sign(headline):
    assert headline.parse_labels(["+GLFF=glff", "GR-ConvNet (C = 16)=grconvnet"]) == {
        "+GLFF": "glff", "GR-ConvNet (C = 16)": "grconvnet"}
    with pytest.raises(SystemExit, match="LABEL=ROW"):
        headline.parse_labels(["glff"])


CLAIMS = """
## Claims

Two-level paired bootstrap ...

| claim | a | b | metric | a (%) | b (%) | a − b [95% CI] | seed-matched a − b | p (seeds and images) | Holm p | 95% CI (these networks) | p (these networks) | McNemar p | verdict |
|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|
| (a) glff helps | glff | baseline | iou_0.25 | 81.0 | 80.1 | +0.9 [-2.0, +3.1] | +1.0, +0.5, +1.2 | 0.400 | 0.800 | [-0.5, +2.1] | 0.030 | 0.040 (9/3) | not shown (Holm p ≥ 0.05) |
| (b) drops | glff | baseline | drop_0.25_0.45 | 20.0 | 18.0 | +2.0 [+1.0, +3.0] | +2.0, +2.1, +1.9 | 0.002 | 0.004 | [+1.1, +2.9] | 0.001 | 0.002 (9/1) | contradicted (b drops less) |

## Paired comparisons at IoU 0.25
"""


def test_verdicts_are_the_claims_table_word_for_word(headline, tmp_path):
    p = tmp_path / "report.md"
    p.write_text(REPORT.split("## Curves")[0] + CLAIMS)
    assert headline.verdicts(p).splitlines() == [
        "- *(a) glff helps* (glff vs baseline, iou_0.25): **not shown (Holm p ≥ 0.05)**; a − b = +0.9 [-2.0, +3.1] points, "
        "p = 0.400 (seeds and test items), Holm p = 0.800; these networks: p = 0.030",
        "- *(b) drops* (glff vs baseline, drop_0.25_0.45): **contradicted (b drops less)**; a − b = +2.0 [+1.0, +3.0] points, "
        "p = 0.002 (seeds and test items), Holm p = 0.004; these networks: p = 0.001"]
    readme = (f"x\n<!-- verdicts from {p} -->\n{headline.verdicts(p)}\n<!-- end -->\n"
              f"<!-- table from {p}: +GLFF=glff; B (C = 1)=baseline -->\nold\n<!-- end -->\n")
    (v, t) = headline.blocks(readme)
    assert v[:2] == ("verdicts", str(p)) and headline.render(*v[:3]) == v[3]
    assert t[:3] == ("table", str(p), "+GLFF=glff; B (C = 1)=baseline") and t[3] == "old"
    assert headline.render(*t[:3]).splitlines()[2].startswith("| B (C = 1) | 3 (3/3) |")
    p.write_text(REPORT)
    with pytest.raises(SystemExit, match="no 'Claims' table"):
        headline.verdicts(p)
