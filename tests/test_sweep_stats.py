"""Seed-study statistics (zoo/stats.py) on small inputs with known answers, and the seed-study
sections of ``zoo sweep report`` on a hand-made study (issue 18)."""
import csv
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from zoo.errors import ConfigError
from zoo.stats import mcnemar_exact, mcnemar_seed_matched, mean_interval, paired_bootstrap


def test_mean_interval_is_the_student_t_interval():
    st = mean_interval([0.5, 0.6, 0.7])
    half = 4.302652729911275 * 0.1 / math.sqrt(3)         # t(0.975, 2) · sd / sqrt(n)
    assert st["n"] == 3 and st["mean"] == pytest.approx(0.6) and st["sd"] == pytest.approx(0.1)
    assert st["lo"] == pytest.approx(0.6 - half) and st["hi"] == pytest.approx(0.6 + half)
    one = mean_interval([0.4])
    assert one["mean"] == 0.4 and math.isnan(one["sd"]) and math.isnan(one["lo"])
    with pytest.raises(ConfigError, match="values"):
        mean_interval([])


def test_mcnemar_exact_on_a_hand_made_table():
    from scipy import stats

    # 2x2 table: both right 5, a only 2, b only 8, both wrong 5
    a = np.array([1] * 5 + [1] * 2 + [0] * 8 + [0] * 5)
    b = np.array([1] * 5 + [0] * 2 + [1] * 8 + [0] * 5)
    res = mcnemar_exact(a, b)
    assert (res["n"], res["a_only"], res["b_only"]) == (20, 2, 8)
    assert res["p"] == pytest.approx(112 / 1024)                 # 2 · P(X <= 2), X ~ Binomial(10, 1/2)
    assert res["p"] == pytest.approx(stats.binomtest(2, 10, 0.5).pvalue)
    assert mcnemar_exact(a, a)["p"] == 1.0                      # no discordant item
    with pytest.raises(ConfigError, match="0/1"):
        mcnemar_exact([0, 2], [0, 1])
    pooled = mcnemar_seed_matched({0: a[:10], 1: a[10:], 7: a[:10]}, {0: b[:10], 1: b[10:]})
    assert pooled["seeds"] == [0, 1] and (pooled["a_only"], pooled["b_only"]) == (2, 8)
    assert pooled["p"] == pytest.approx(112 / 1024)


def test_paired_bootstrap_known_answers():
    n = 200
    a = np.zeros(n, int)
    b = np.zeros(n, int)
    a[:40] = 1                      # a only right on 40 images, b only on 10
    b[40:50] = 1
    res = paired_bootstrap(a, b, n_boot=20000, seed=0)
    se = math.sqrt((50 / n - 0.15 ** 2) / n)                      # the normal approximation of the mean of d
    assert res["diff"] == pytest.approx(0.15) and res["n"] == n
    assert res["lo"] == pytest.approx(0.15 - 1.96 * se, abs=0.01) and res["hi"] == pytest.approx(0.15 + 1.96 * se, abs=0.01)
    assert res["p"] < 0.001
    a = np.zeros(n, int)
    b = np.zeros(n, int)
    a[:10] = 1                      # a only right on 10 images, b only on 8, both on 20
    b[10:18] = 1
    a[100:120] = b[100:120] = 1
    res = paired_bootstrap(a, b, n_boot=20000, seed=0)
    assert res["diff"] == pytest.approx((10 - 8) / n)
    # the resampled sum of d is discrete (steps of 1): "as far from diff as diff" counts the ties, so
    # the normal approximation takes a continuity correction of half a step
    z = (2 - 0.5) / math.sqrt(n * (18 / n - 0.01 ** 2))
    from scipy import stats

    assert res["p"] == pytest.approx(2 * stats.norm.sf(z), abs=0.02)
    same = paired_bootstrap(a, a, n_boot=500)
    assert same["diff"] == 0 and same["p"] == 1.0 and same["lo"] == same["hi"] == 0
    assert paired_bootstrap(a, b, n_boot=500, seed=3) == paired_bootstrap(a, b, n_boot=500, seed=3)


def test_paired_bootstrap_averages_seeds_per_image():
    a = np.array([[1, 1, 0, 0], [1, 0, 0, 0], [1, 1, 1, 0]])     # 3 seeds x 4 images
    b = np.array([[0, 1, 0, 1], [0, 1, 0, 1]])                   # 2 seeds
    res = paired_bootstrap(a, b, n_boot=1000)
    d = a.mean(0) - b.mean(0)
    assert res["diff"] == pytest.approx(d.mean())
    assert min(d) <= res["lo"] <= res["diff"] <= res["hi"] <= max(d)
    with pytest.raises(ConfigError, match="same images"):
        paired_bootstrap(a, b[:, :3])


# -- the report of a hand-made study -------------------------------------------------------------
IDS = [f"synthetic-0-{i:06d}" for i in range(10)]
# per configuration and seed, the images right at IoU 0.25 (of 10), and at IoU 0.45
RIGHT = {
    "base": {0: ({0, 1, 2, 3, 4}, {0, 1}), 1: ({0, 1, 2, 3, 4, 5}, {0, 1}), 2: ({0, 1, 2, 3, 4, 5, 6}, {0})},
    "plus": {0: ({0, 1, 2, 3, 4, 5, 6, 7}, {0, 1, 2}), 1: ({0, 1, 2, 3, 4, 5, 6, 7, 8}, {0, 1}),
             2: ({0, 1, 2, 3, 4, 5, 6, 7, 8, 9}, {0, 1, 2, 3})},
}


def _write_trial(run: Path, right25: set, right45: set, curve: list[float]):
    run.mkdir(parents=True)
    cols = ["acc_iou25", "acc_iou30", "acc_iou35", "acc_iou40", "acc_iou45", "acc_iou25_ang15"]
    with open(run / "test_items.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["item", "id", *cols, "cx", "cy", "angle", "width", "jaw", "quality"])
        for i, sid in enumerate(IDS):
            r25, r45 = int(i in right25), int(i in right45)
            w.writerow([i, sid, r25, r25, r45, r45, r45, r25, 10, 10, 0, 20, 10, 0.9])
    (run / "logs").mkdir()
    with open(run / "logs" / "metrics.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["epoch", "step", "train/loss", "val/acc"])
        for e, v in enumerate(curve):
            w.writerow([e, e * 10 + 5, 0.5, ""])
            w.writerow([e, e * 10 + 9, "", v])
    acc = {c: (len(right25) if c in ("acc_iou25", "acc_iou30", "acc_iou25_ang15") else len(right45)) / 10 for c in cols}
    return {f"test/{c}": v for c, v in acc.items()}


def _study(tmp_path: Path):
    import optuna
    from optuna.distributions import CategoricalDistribution

    spec_path = tmp_path / "fake.yaml"
    spec_path.write_text(yaml.safe_dump({
        "study": "fake", "metric": "val/acc", "test": True,
        "sampler": {"type": "repeat", "seeds": [0, 1, 2],
                    "configs": [{"name": "base", "model.glff": False}, {"name": "plus", "model.glff": True}]},
        "claims": [{"name": "plus helps", "a": "plus", "b": "base", "metric": "iou_0.25"},
                   {"a": "plus", "b": "base", "metric": "iou_0.45"},
                   {"name": "plus drops less", "a": "plus", "b": "base", "metric": "drop_0.25_0.45"}],
        "sizes": {"smoke": []}}))
    study = optuna.create_study(study_name="fake", direction="maximize")
    dists = {"config": CategoricalDistribution([0, 1]), "seed": CategoricalDistribution([0, 1, 2])}
    for ci, name in enumerate(("base", "plus")):
        for seed, (r25, r45) in RIGHT[name].items():
            run = tmp_path / "runs" / f"{name}-{seed}"
            curve = [0.2, 0.4, 0.45, 0.452, 0.455] if name == "base" else [0.3, 0.6, 0.8, 0.801]
            test = _write_trial(run, r25, r45, curve)
            study.add_trial(optuna.trial.create_trial(
                params={"config": ci, "seed": seed}, distributions=dists, value=curve[-1],
                user_attrs={"run_dir": str(run), "test_items": str(run / "test_items.csv"), "test": test,
                            "converged": not (name == "base" and seed == 2), "config": {"name": name, "seed": seed}}))
    return study, spec_path


def _table(md: str, heading: str) -> list[list[str]]:
    block = md.split(heading, 1)[1]
    rows = [line for line in block.splitlines() if line.startswith("|")]
    out = []
    for line in rows:
        if set(line) <= set("|-: "):
            continue
        out.append([c.strip() for c in line.strip("|").split("|")])
        if len(out) > 1 and not block.split(line, 1)[1].lstrip(" ").startswith("\n|"):
            break
    return out


def test_report_tables_of_a_hand_made_seed_study(tmp_path):
    from zoo.sweep import load_spec, write_report

    study, spec_path = _study(tmp_path)
    spec = load_spec(spec_path)
    md = write_report(study, tmp_path / "report", spec).read_text()
    acc = _table(md, "## Test accuracy over seeds")
    assert acc[0][:4] == ["configuration", "seeds", "converged", "IoU 0.25"] and acc[0][-1] == "IoU 0.25, 15°"
    rows = {r[0]: r for r in acc[1:]}
    assert rows["base"][1:3] == ["3", "2/3"] and rows["plus"][1:3] == ["3", "3/3"]
    half = 4.302652729911275 * 10.0 / math.sqrt(3)           # seeds 50/60/70 %: sd 10 points
    assert rows["base"][3] == f"60.0 ± 10.0 [{60 - half:.1f}, {60 + half:.1f}]"
    assert rows["plus"][3] == f"90.0 ± 10.0 [{90 - half:.1f}, {90 + half:.1f}]"
    sd45 = np.std([20, 20, 10], ddof=1)
    assert rows["base"][7].startswith(f"16.7 ± {sd45:.1f} [")
    assert "trial 2 (base, seed 2)" in md                     # the run that hit max_epochs

    claims = _table(md, "## Claims")
    assert claims[0][:4] == ["claim", "a", "b", "metric"]
    c25 = claims[1]
    assert c25[:6] == ["plus helps", "plus", "base", "iou_0.25", "90.0", "60.0"]
    A = np.array([[int(i in RIGHT["plus"][s][0]) for i in range(10)] for s in (0, 1, 2)])
    B = np.array([[int(i in RIGHT["base"][s][0]) for i in range(10)] for s in (0, 1, 2)])
    boot = paired_bootstrap(A, B, n_boot=10000, seed=0)
    assert c25[6] == f"{100 * boot['diff']:+.1f} [{100 * boot['lo']:+.1f}, {100 * boot['hi']:+.1f}]" and c25[6].startswith("+30.0")
    assert c25[7] == f"{boot['p']:.3f}" if boot["p"] >= 0.001 else f"{boot['p']:.2g}"
    # seed-matched McNemar: plus right where base wrong on 3 + 3 + 3 = 9 pairs, never the reverse
    assert c25[8] == f"{2 * 0.5 ** 9:.3f} (9/0)"
    assert c25[9] == ("supported (a > b)" if boot["p"] < 0.05 else "not shown (p ≥ 0.05)")
    assert claims[2][0] == "plus vs base" and claims[2][3] == "iou_0.45" and claims[2][4:6] == ["30.0", "16.7"]
    # right at IoU 0.25, wrong at 0.45: base 3 + 4 + 6 of 30 images, plus 5 + 7 + 6: plus drops more
    drop = claims[3]
    assert drop[:6] == ["plus drops less", "plus", "base", "drop_0.25_0.45", "60.0", "43.3"]
    D = {k: np.array([[int(i in RIGHT[k][s][0] and i not in RIGHT[k][s][1]) for i in range(10)] for s in (0, 1, 2)])
         for k in ("plus", "base")}
    boot = paired_bootstrap(D["plus"], D["base"], n_boot=10000, seed=0)
    assert drop[6] == f"{100 * boot['diff']:+.1f} [{100 * boot['lo']:+.1f}, {100 * boot['hi']:+.1f}]" and drop[6].startswith("+16.7")
    assert drop[9] == ("contradicted (b drops less)" if boot["p"] < 0.05 else "not shown (p ≥ 0.05)")
    assert "such a claim says that a drops less than b" in md

    pairs = _table(md, "## Paired comparisons at IoU 0.25")
    assert pairs[1][:2] == ["base", "plus"] and pairs[1][2].startswith("-30.0")
    for png in ("learning_curves.png", "accuracy_vs_iou.png"):
        assert (tmp_path / "report" / png).stat().st_size > 5000 and f"![{png}]({png})" in md


def test_report_writes_the_trials_table_as_csv(tmp_path):
    from zoo.sweep import load_spec, write_report

    study, spec_path = _study(tmp_path)
    spec = load_spec(spec_path)
    md = write_report(study, tmp_path / "report", spec).read_text()
    with open(tmp_path / "report" / "trials.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["number"]) for r in rows] == [t.number for t in study.trials]
    for r, t in zip(rows, study.trials):
        assert r["state"] == t.state.name and r["config"] == spec.config_names()[t.params["config"]]
        assert r["seed"] == str(t.params["seed"]) and r["run_dir"] == t.user_attrs.get("run_dir", "")
        assert float(r[spec.metric]) == pytest.approx(t.value, rel=1e-5)
        assert r["converged"] == str(t.user_attrs.get("converged", ""))
    trials_block = md.split("## Trials", 1)[1].split("##", 1)[0]
    assert "| base |" in trials_block and "| plus |" in trials_block    # configurations by name


def test_learning_curve_reads_one_value_per_epoch(tmp_path):
    from zoo.sweep.seeds import learning_curve

    study, _ = _study(tmp_path)
    t = study.trials[0]
    assert learning_curve(t, "val/acc") == [(0, 0.2), (1, 0.4), (2, 0.45), (3, 0.452), (4, 0.455)]
    assert learning_curve(t, "val/nope") == []


def test_report_refuses_to_pair_different_test_images(tmp_path):
    from zoo.sweep import load_spec, write_report

    study, spec_path = _study(tmp_path)
    path = Path(study.trials[0].user_attrs["test_items"])
    text = path.read_text().replace("synthetic-0-000003", "synthetic-1-000003")
    path.write_text(text)
    md = write_report(study, tmp_path / "report", load_spec(spec_path)).read_text()
    assert "Not compared: the trials' test_items.csv list different test images (2 different id lists" in md
    assert "## Claims" not in md and "## Test accuracy over seeds" in md


def test_plot_points_writes_a_png_with_the_old_signature(tmp_path):
    from zoo.sweep import plot_points

    out = plot_points(tmp_path / "p.png", "title", "x", "y", [0, 1, 2], [0.1, float("nan"), 0.3], line=[0.1, 0.1, 0.3],
                      labels=["a", "b", "c"], means=([0, 2], [0.1, 0.3]))
    data = out.read_bytes()
    assert out == tmp_path / "p.png" and data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000


@pytest.mark.parametrize("written", ["absolute", "relative to another folder"])
def test_report_puts_simulated_success_beside_each_row_joined_by_run_folder(tmp_path, written):
    from zoo.sweep import load_spec, write_report

    study, spec_path = _study(tmp_path)
    spec = load_spec(spec_path)
    sim = tmp_path / "report" / "sim"
    sim.mkdir(parents=True)
    fields = ["label", "run_dir", "evaluated", "rect_correct", "rect_accuracy", "sim_rate", "geometric_rate",
              "rect_correct_sim_fail", "fp_sim_rate", "fp_geo_rate"]
    # a simulation run from another working directory records the run folder relative to it
    runs = tmp_path / "runs" if written == "absolute" else Path("state") / "runs"
    rows = [  # base: seeds 0 and 1 measured (seed 2 not); plus: seed 0; one run of another study
        ["base-0", runs / "base-0", 30, 20, 20 / 30, 0.6, 0.5, 2, 0.1, 0.15],
        ["base-1", runs / "base-1", 30, 10, 10 / 30, 0.4, 0.3, 4, 0.4, ""],
        ["plus-0", runs / "plus-0", 30, 24, 0.8, 0.9, 0.8, 0, 0.0, 0.0],
        ["other", tmp_path / "elsewhere", 30, 1, 1 / 30, 0.1, 0.1, 0, 0.0, 0.0],
    ]
    with open(sim / "false_positives.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(fields)
        w.writerows(rows)
    md = write_report(study, tmp_path / "report", spec).read_text()
    table = {r[0]: r for r in _table(md, "## Simulated grasp success")[1:]}
    assert set(table) == {"base", "plus"}
    assert table["base"][1:3] == ["2", "60"]
    assert table["base"][3] == f"50.0 ± {100 * np.std([20 / 30, 10 / 30], ddof=1):.1f}"
    assert table["base"][4] == f"50.0 ± {100 * np.std([0.6, 0.4], ddof=1):.1f}"
    assert table["base"][7] == "15.0"                        # one seed has no geometric FP rate
    assert table["base"][-1] == "6/30" and table["plus"][-1] == "0/24"
    assert table["plus"][1:5] == ["1", "30", "80.0", "90.0"]


def test_report_without_a_simulation_file_has_no_simulation_table(tmp_path):
    from zoo.sweep import load_spec, write_report

    study, spec_path = _study(tmp_path)
    assert "## Simulated grasp success" not in write_report(study, tmp_path / "report", load_spec(spec_path)).read_text()


@pytest.mark.parametrize("metric, column", [
    ("iou_0.25", "acc_iou25"), ("iou_0.45", "acc_iou45"), ("angle_15", "acc_iou25_ang15"),
    ("iou_0.30_angle_15", "acc_iou30_ang15"), ("acc_iou35", "acc_iou35"),
    ("drop_0.25_0.45", "drop:acc_iou25:acc_iou45"), ("drop_0.45_0.25", None), ("drop_0.25", None), ("map", None),
])
def test_claim_metrics_name_their_test_items_columns(metric, column):
    from zoo.sweep.spec import test_column

    assert test_column(metric) == column


def test_report_reads_run_folders_moved_with_the_spec(tmp_path):
    """A study's records copied elsewhere (journal's absolute run folders gone): the report reads
    each trial from <spec dir>/runs/<study>/<folder> and gives the same tables."""
    import shutil

    from zoo.sweep import load_spec, write_report

    (tmp_path / "old").mkdir()
    study, spec_path = _study(tmp_path / "old")
    before = write_report(study, tmp_path / "before", load_spec(spec_path)).read_text()
    new = tmp_path / "new"
    (new / "runs").mkdir(parents=True)
    shutil.copy(spec_path, new / "fake.yaml")
    shutil.move(str(tmp_path / "old" / "runs"), str(new / "runs" / "fake"))
    gone = write_report(study, tmp_path / "gone", None).read_text()
    assert "## Test accuracy over seeds" not in gone          # without the spec, nothing to relocate to
    after = write_report(study, tmp_path / "after", load_spec(new / "fake.yaml")).read_text()
    for heading in ("## Test accuracy over seeds", "## Claims", "## Paired comparisons at IoU 0.25"):
        assert _table(after, heading) == _table(before, heading)
    with open(tmp_path / "after" / "trials.csv", newline="") as fh:
        assert all(r["run_dir"].startswith(str(new / "runs" / "fake")) for r in csv.DictReader(fh))
    assert all(t.user_attrs["run_dir"].startswith(str(tmp_path / "old")) for t in study.get_trials())   # storage unchanged
