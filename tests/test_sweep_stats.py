"""Seed-study statistics (zoo/stats.py) on small inputs with known answers, and the seed-study
sections of ``zoo sweep report`` on a hand-made study (issue 18)."""
import csv
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from zoo.errors import ConfigError
from zoo.stats import holm, mcnemar_exact, mcnemar_seed_matched, mean_interval, paired_bootstrap, seed_multisets, \
    two_level_bootstrap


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


def test_two_level_bootstrap_sees_the_seed_variance_that_the_item_bootstrap_hides():
    # 2000 items; per seed, a network is right on a share of them. Row a's seeds are right on 60, 70 and
    # 80 % of the items, row b's (the same seeds) on 74, 64 and 63 %: a − b = +2.7 points on average, but the
    # seed-matched differences are −14, +6 and +17: retraining moves the difference far more than the items do.
    rng = np.random.default_rng(5)
    n = 2000

    def row(shares):
        return np.stack([(rng.random(n) < q).astype(int) for q in shares])

    a, b = row([0.60, 0.70, 0.80]), row([0.74, 0.64, 0.63])
    item = paired_bootstrap(a, b, n_boot=4000, seed=0)
    two = two_level_bootstrap(a, b, [0, 1, 2], [0, 1, 2], n_boot=4000, seed=0)
    assert item["diff"] == pytest.approx(two["diff"]) == pytest.approx(a.mean() - b.mean())
    assert item["p"] < 0.01                    # these three networks per row: a is better on these items
    assert two["p"] > 0.3                      # retrained networks: not told apart
    assert two["hi"] - two["lo"] > 4 * (item["hi"] - item["lo"])
    assert two["paired"] and two["multisets"] == 10 == seed_multisets(3) and seed_multisets(5) == 126
    assert [round(100 * v) for v in two["seed_diffs"].values()] == [round(100 * (a[i].mean() - b[i].mean())) for i in range(3)]
    # deterministic, and the seed level alone: with one item per network the items add nothing
    assert two_level_bootstrap(a, b, [0, 1, 2], [0, 1, 2], n_boot=4000, seed=0) == two
    # rows whose seeds differ are drawn apart: 10 x 10 seed draws
    apart = two_level_bootstrap(a, b, [0, 1, 2], [3, 4, 5], n_boot=4000, seed=0)
    assert not apart["paired"] and apart["multisets"] == 100 and apart["seed_diffs"] == {}


def test_two_level_bootstrap_without_seed_spread_is_the_item_bootstrap_and_tests_a_null():
    # every seed of a row is the same network: the seed level changes nothing
    base = np.zeros(200, int)
    base[:100] = 1
    plus = base.copy()
    plus[100:130] = 1                          # right on 30 more items
    a, b = np.stack([plus] * 3), np.stack([base] * 3)
    two = two_level_bootstrap(a, b, n_boot=4000, seed=0)
    item = paired_bootstrap(a, b, n_boot=4000, seed=0)
    assert two["diff"] == pytest.approx(0.15) and two["p"] < 0.001
    assert two["lo"] == pytest.approx(item["lo"], abs=0.01) and two["hi"] == pytest.approx(item["hi"], abs=0.01)
    # against a − b = 0.15 (the observed difference) nothing is extreme: p = 1
    assert two_level_bootstrap(a, b, n_boot=4000, seed=0, null=0.15)["p"] == 1.0
    with pytest.raises(ConfigError, match="same items"):
        two_level_bootstrap(a, b[:, :10])
    with pytest.raises(ConfigError, match="seed labels"):
        two_level_bootstrap(a, b, [0, 1], [0, 1, 2])


def test_holm_against_a_hand_computed_family():
    # p sorted: 0.01 (x4 = 0.04), 0.02 (x3 = 0.06), 0.03 (x2 = 0.06), 0.04 (x1 = 0.04 -> kept monotone: 0.06)
    assert holm([0.03, 0.01, 0.04, 0.02]) == pytest.approx([0.06, 0.04, 0.06, 0.06])
    # at alpha 0.05 only the smallest stays significant, where unadjusted all four were
    assert [p < 0.05 for p in holm([0.03, 0.01, 0.04, 0.02])] == [False, True, False, False]
    # capped at 1; NaN stays NaN and is not counted in the family (m = 2)
    out = holm([0.6, math.nan, 0.01])
    assert out[0] == pytest.approx(min(1.0, max(0.02, 0.6))) and math.isnan(out[1]) and out[2] == pytest.approx(0.02)
    assert holm([0.5, 0.7, 0.9]) == pytest.approx([1.0, 1.0, 1.0]) and holm([]) == []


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
    fmt = lambda p: f"{p:.3f}" if p >= 0.001 else f"{p:.2g}"  # noqa: E731
    assert claims[0] == ["claim", "a", "b", "metric", "a (%)", "b (%)", "a − b [95% CI]", "seed-matched a − b",
                         "p (seeds and images)", "Holm p", "95% CI (these networks)", "p (these networks)", "McNemar p", "verdict"]
    two = two_level_bootstrap(A, B, [0, 1, 2], [0, 1, 2], n_boot=10000, seed=0)
    item = paired_bootstrap(A, B, n_boot=10000, seed=0)
    assert c25[6] == f"{100 * two['diff']:+.1f} [{100 * two['lo']:+.1f}, {100 * two['hi']:+.1f}]" and c25[6].startswith("+30.0")
    assert c25[7] == "+30.0, +30.0, +30.0"                      # seed s of plus against seed s of base
    assert c25[8] == fmt(two["p"])
    D = {k: np.array([[int(i in RIGHT[k][s][0] and i not in RIGHT[k][s][1]) for i in range(10)] for s in (0, 1, 2)])
         for k in ("plus", "base")}
    A45 = np.array([[int(i in RIGHT["plus"][s][1]) for i in range(10)] for s in (0, 1, 2)])
    B45 = np.array([[int(i in RIGHT["base"][s][1]) for i in range(10)] for s in (0, 1, 2)])
    family = [two["p"], two_level_bootstrap(A45, B45, [0, 1, 2], [0, 1, 2], n_boot=10000, seed=0)["p"],
              two_level_bootstrap(D["plus"], D["base"], [0, 1, 2], [0, 1, 2], n_boot=10000, seed=0)["p"]]
    adjusted = holm(family)
    assert c25[9] == fmt(adjusted[0]) and claims[2][9] == fmt(adjusted[1]) and claims[3][9] == fmt(adjusted[2])
    assert c25[10] == f"[{100 * item['lo']:+.1f}, {100 * item['hi']:+.1f}]" and c25[11] == fmt(item["p"])
    # seed-matched McNemar: plus right where base wrong on 3 + 3 + 3 = 9 pairs, never the reverse
    assert c25[12] == f"{2 * 0.5 ** 9:.3f} (9/0)"
    assert c25[13] == ("supported (a > b)" if adjusted[0] < 0.05 else "not shown (Holm p ≥ 0.05)")
    assert "Two-level paired bootstrap" in md and "Holm" in md and "only 10 distinct draws" in md
    assert claims[2][0] == "plus vs base" and claims[2][3] == "iou_0.45" and claims[2][4:6] == ["30.0", "16.7"]
    # right at IoU 0.25, wrong at 0.45: base 3 + 4 + 6 of 30 images, plus 5 + 7 + 6: plus drops more
    drop = claims[3]
    assert drop[:6] == ["plus drops less", "plus", "base", "drop_0.25_0.45", "60.0", "43.3"]
    boot = two_level_bootstrap(D["plus"], D["base"], [0, 1, 2], [0, 1, 2], n_boot=10000, seed=0)
    assert drop[6] == f"{100 * boot['diff']:+.1f} [{100 * boot['lo']:+.1f}, {100 * boot['hi']:+.1f}]" and drop[6].startswith("+16.7")
    assert drop[13] == ("contradicted (b drops less)" if adjusted[2] < 0.05 else "not shown (Holm p ≥ 0.05)")
    assert "such a claim says that a drops less than b" in md

    pairs = _table(md, "## Paired comparisons at IoU 0.25")
    assert pairs[0] == ["a", "b", "a − b [95% CI]", "p (seeds and images)", "p (these networks)", "McNemar p"]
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
    from zoo.planar.report import test_column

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


def test_trials_csv_best_validation_is_the_best_epoch_not_the_last(tmp_path):
    from zoo.sweep import load_spec, write_report

    study, spec_path = _study(tmp_path)
    run = tmp_path / "runs" / "plus-1"
    with open(run / "logs" / "metrics.csv", "w", newline="") as f:      # peaks at epoch 1, ends lower
        w = csv.writer(f)
        w.writerow(["epoch", "step", "val/acc"])
        for e, v in enumerate([0.3, 0.9, 0.75, 0.7]):
            w.writerow([e, e * 10 + 9, v])
    write_report(study, tmp_path / "report", load_spec(spec_path))
    with open(tmp_path / "report" / "trials.csv", newline="") as fh:
        rows = {(r["config"], r["seed"]): r for r in csv.DictReader(fh)}
    assert rows[("plus", "1")]["best_val/acc"] == "0.9" and rows[("plus", "1")]["best_epoch"] == "1"
    assert rows[("plus", "1")]["val/acc"] == "0.801"                      # the objective: the last validation
    assert rows[("base", "0")]["best_val/acc"] == "0.455" and rows[("base", "0")]["best_epoch"] == "4"


@pytest.mark.timeout(600)
def test_more_seeds_in_the_spec_add_only_the_missing_trials_on_resume(tmp_path):
    # a verdict that hinges on seeds: the spec's seeds go from [0, 1] to [0, 1, 2]; the resumed study runs
    # the two new (configuration, seed) trials and leaves the four finished ones as they were
    import optuna

    from zoo.cli import main
    from zoo.sweep import default_storage, open_storage

    tiny = ["model=ggcnn", "trainer=debug", "trainer.limit_train_batches=1", "callbacks=minimal", "logger=none",
            "data.n_train=4", "data.n_val=2", "data.n_test=2", "data.batch_size=2", "data.num_workers=0", "data.image_size=64"]
    spec = {"study": "more", "metric": "val/loss", "direction": "minimize", "pruner": {"type": "none"}, "sizes": {"smoke": tiny},
            "sampler": {"type": "repeat", "seeds": [0, 1], "configs": [{"name": "slow", "model.optim.lr": 0.001},
                                                                     {"name": "fast", "model.optim.lr": 0.01}]},
            "claims": [{"name": "fast beats slow", "a": "fast", "b": "slow", "metric": "iou_0.25"}]}
    path = tmp_path / "more.yaml"
    path.write_text(yaml.safe_dump(spec))

    def trials():
        return optuna.load_study(study_name="more", storage=open_storage(default_storage(tmp_path, "more"))).get_trials()

    assert main(["sweep", str(path)]) == 0
    first = {t.number: (t.params["config"], t.params["seed"], t.datetime_complete, t.user_attrs["run_dir"]) for t in trials()}
    assert sorted((c, s) for c, s, _, _ in first.values()) == [(0, 0), (0, 1), (1, 0), (1, 1)]
    spec["sampler"]["seeds"] = [0, 1, 2]
    path.write_text(yaml.safe_dump(spec))
    assert main(["sweep", str(path)]) == 0
    done = [t for t in trials() if t.state.name == "COMPLETE"]
    assert sorted((t.params["config"], t.params["seed"]) for t in done) == [(c, s) for c in (0, 1) for s in (0, 1, 2)]
    for t in done:
        if t.number in first:                   # finished before: not trained again
            assert (t.params["config"], t.params["seed"], t.datetime_complete, t.user_attrs["run_dir"]) == first[t.number]
        else:
            assert t.params["seed"] == 2
    assert len(trials()) == 6
    # a configuration added at the end of the list: its three trials run, nothing else
    before = {t.number: t.datetime_complete for t in trials()}
    spec["sampler"]["configs"].append({"name": "faster", "model.optim.lr": 0.02})
    path.write_text(yaml.safe_dump(spec))
    assert main(["sweep", str(path)]) == 0
    done = [t for t in trials() if t.state.name == "COMPLETE"]
    assert sorted((t.params["config"], t.params["seed"]) for t in done) == [(c, s) for c in (0, 1, 2) for s in (0, 1, 2)]
    assert all(t.datetime_complete == before[t.number] for t in done if t.number in before)
    assert {t.user_attrs["config"]["name"] for t in done if t.number not in before} == {"faster"}
    # a configuration put in front of the others would give the recorded trials' places to other rows: refused
    spec["sampler"]["configs"].insert(0, {"name": "first", "model.optim.lr": 0.005})
    path.write_text(yaml.safe_dump(spec))
    assert main(["sweep", str(path)]) != 0
    assert len(trials()) == 9


def test_a_study_recorded_with_categorical_seeds_resumes_and_refuses_new_seeds_naming_reuse(tmp_path, capsys):
    """A repeat study of an earlier GraspZoo records config and seed as categoricals: resumed with the
    same spec it runs its missing point with them; new seeds (which Optuna cannot add to those
    choices) are refused with one line that says to run them as a study reusing this one."""
    import optuna
    from optuna.distributions import CategoricalDistribution

    from zoo.cli import main
    from zoo.sweep import open_storage

    tiny = ["model=ggcnn", "trainer=debug", "trainer.limit_train_batches=1", "callbacks=minimal", "logger=none",
            "data.n_train=4", "data.n_val=2", "data.n_test=2", "data.batch_size=2", "data.num_workers=0", "data.image_size=64"]
    configs = [{"name": "slow", "model.optim.lr": 0.001}, {"name": "fast", "model.optim.lr": 0.01}]
    spec = {"study": "old", "metric": "val/loss", "direction": "minimize", "pruner": {"type": "none"}, "sizes": {"smoke": tiny},
            "sampler": {"type": "repeat", "seeds": [0, 1], "configs": configs}}
    path = tmp_path / "old.yaml"
    path.write_text(yaml.safe_dump(spec))
    storage = open_storage(str(tmp_path / "old.journal"))
    study = optuna.create_study(study_name="old", storage=storage, direction="minimize")
    dists = {"config": CategoricalDistribution([0, 1]), "seed": CategoricalDistribution([0, 1])}
    for c, s in [(0, 0), (1, 0), (0, 1)]:
        study.add_trial(optuna.trial.create_trial(params={"config": c, "seed": s}, distributions=dists, value=1.0,
                                                  user_attrs={"config": {**configs[c], "seed": s}}))
    assert main(["sweep", str(path)]) == 0
    trials = optuna.load_study(study_name="old", storage=storage).get_trials()
    assert [(t.params["config"], t.params["seed"], t.state.name) for t in trials][3] == (1, 1, "COMPLETE")
    assert trials[3].distributions == dists
    spec["sampler"]["seeds"] = [0, 1, 2]
    path.write_text(yaml.safe_dump(spec))
    capsys.readouterr()
    assert main(["sweep", str(path)]) != 0
    err = capsys.readouterr().err
    assert "spec.sampler.seeds" in err and "reuse: [old]" in err and "seeds [2]" in err
    assert len(optuna.load_study(study_name="old", storage=storage).get_trials()) == 4


def test_report_reads_a_reused_trial_from_the_folder_of_the_study_that_ran_it(tmp_path):
    """Records moved with the spec: a trial reused from another study whose trial number is also one
    of this study's own trials is read from the other study's folder, not this study's."""
    import shutil

    import optuna

    from zoo.sweep import load_spec
    from zoo.sweep.report import locate_runs

    old, new = tmp_path / "old", tmp_path / "new"
    runs = {s: old / "runs" / s / "trial-0000" for s in ("first", "fake")}
    for s, run in runs.items():
        run.mkdir(parents=True)
        (run / "test_items.csv").write_text(f"item,id,acc_iou25\n0,{s},1\n")
    study = optuna.create_study(study_name="fake")
    own = {"run_dir": str(runs["fake"]), "test_items": str(runs["fake"] / "test_items.csv")}
    reused = {"run_dir": str(runs["first"]), "test_items": str(runs["first"] / "test_items.csv"),
              "reused_from": {"study": "first", "trial": 0}}
    for attrs in (own, reused):
        study.add_trial(optuna.trial.create_trial(value=0.5, user_attrs=attrs))
    (tmp_path / "spec").mkdir()
    _, spec_path = _study(tmp_path / "spec")
    new.mkdir()
    shutil.copy(spec_path, new / "fake.yaml")
    shutil.move(str(old / "runs"), str(new / "runs"))
    located = locate_runs(study.get_trials(), load_spec(new / "fake.yaml"))
    assert [t.user_attrs["run_dir"] for t in located] == [str(new / "runs" / "fake" / "trial-0000"),
                                                           str(new / "runs" / "first" / "trial-0000")]
    assert located[1].user_attrs["test_items"] == str(new / "runs" / "first" / "trial-0000" / "test_items.csv")
