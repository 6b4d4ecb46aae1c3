"""studies/rejudge_convergence.py: committed trials judged again under today's plateau rule."""
from tests.conftest import load_study_script


def _config(max_epochs=40, scheduler="cosine"):
    return {"model": {"optim": {"scheduler": scheduler, "min_lr_ratio": 0.01}}, "trainer": {"max_epochs": max_epochs}}


def _record(values, stopped, min_epochs=1):
    return {"rule": {"monitor": "val/acc", "min_delta": 0.01, "patience": 3, "min_epochs": min_epochs},
            "stopped_epoch": stopped, "converged": True,
            "history": [{"epoch": e, "val/acc": v} for e, v in enumerate(values)]}


def test_a_level_curve_late_in_its_cosine_passes_and_a_rising_or_early_one_fails():
    mod = load_study_script("studies/rejudge_convergence.py", "rejudge_convergence")
    rule = {"trend_window": 5, "lr_fraction": 0.25}
    level = [0.5] * 5 + [0.80, 0.801, 0.802, 0.801] * 5 + [0.800, 0.802, 0.801]     # 28 validations of 40 epochs
    got = mod.judge(_config(), _record(level, 27), rule)
    assert got["passes"] and got["new_stop"] == 26                # the first epoch whose lr share is <= 1/4
    early = mod.judge(_config(), _record(level[:24], 23), rule)   # stopped at a lr share of 0.35
    assert not early["passes"] and early["failed"] == ["lr"]
    rising = [0.40 + 0.004 * i for i in range(30)]                # 0.4 points per validation
    got = mod.judge(_config(), _record(rising, 29), rule)
    assert not got["passes"] and got["failed"] == ["trend"] and got["why"].startswith("rising")
    one_point = [0.3] * 25 + [0.464, 0.474, 0.464, 0.474, 0.464]   # span exactly 1 point, late in the schedule
    got = mod.judge(_config(), _record(one_point, 29), rule)
    assert not got["passes"] and "span" in got["failed"]
    flat_constant = mod.judge(_config(scheduler="constant"), _record([0.6] * 6, 5), rule)
    assert flat_constant["passes"] and flat_constant["new_stop"] == 4 and flat_constant["lr_at_stop"] is None


def test_the_committed_table_is_what_the_records_give():
    mod = load_study_script("studies/rejudge_convergence.py", "rejudge_convergence")
    assert mod.OUT.read_text() == mod.markdown(mod.rejudge())
