"""Study reports as thread plug-ins: zoo.sweep.plugins imports each thread's report module by the name
that zoo.registry.REPORTS gives, the trials' records choose the plug-in, and the old import paths of
the moved names still work for a release, with a DeprecationWarning."""
from __future__ import annotations

import csv
import re
import textwrap
from pathlib import Path

import pytest
import yaml

import zoo.registry
from zoo.errors import ConfigError


def _trial(tmp_path: Path, name: str, test: dict | None = None, header: list[str] | None = None, config: int = 0,
           seed: int = 0, curve=(0.2, 0.4)):
    """A complete hand-made trial: its run folder (a metrics.csv, a test_items.csv with ``header``) and records."""
    import optuna
    from optuna.distributions import CategoricalDistribution

    run = tmp_path / "runs" / name
    (run / "logs").mkdir(parents=True)
    (run / "logs" / "metrics.csv").write_text("epoch,step,val/score\n" + "".join(f"{e},{e},{v}\n" for e, v in enumerate(curve)))
    attrs = {"run_dir": str(run), "converged": True, "config": {"seed": seed}}
    if header:
        with open(run / "test_items.csv", "w", newline="") as f:
            csv.writer(f).writerow(header)
        attrs["test_items"] = str(run / "test_items.csv")
    if test is not None:
        attrs["test"] = test
    return optuna.trial.create_trial(params={"config": config, "seed": seed}, value=curve[-1], user_attrs=attrs,
                                     distributions={"config": CategoricalDistribution([0, 1]),
                                                    "seed": CategoricalDistribution([0, 1])})


def test_the_registry_names_each_threads_plugin_and_the_trials_choose_it(tmp_path):
    from zoo.sweep import plugins

    assert [p.thread for p in plugins.plugins()] == list(zoo.registry.REPORTS) == ["planar", "tog", "sim"]
    assert [p.module for p in plugins.plugins()] == ["zoo.planar.report", "zoo.tog.report", "zoo.sim.report"]
    tog_metrics = _trial(tmp_path, "a", test={"test/instance_map": 0.5})
    tog_items = _trial(tmp_path, "b", header=["item", "id", "instance_id", "class_name", "task_name", "score", "label"])
    planar_metrics = _trial(tmp_path, "c", test={"test/acc_iou25": 0.5})
    planar_items = _trial(tmp_path, "d", header=["item", "id", "acc_iou25", "acc_iou45"])
    untested = _trial(tmp_path, "e")
    assert plugins.plugin_for([untested, tog_metrics]).thread == "tog"
    assert plugins.plugin_for([tog_items]).thread == "tog"
    assert plugins.plugin_for([planar_metrics]).thread == "planar"
    assert plugins.plugin_for([untested, planar_items]).thread == "planar"
    assert plugins.plugin_for([untested]).thread == "planar"        # the fallback: nothing tested yet
    assert plugins.claim_thread("task_map_stage2") == "tog" and plugins.claim_thread("drop_0.25_0.45") == "planar"
    assert plugins.claim_thread("instance_mAP") is None
    assert plugins.supplements("tog", [], tmp_path) == []           # sim extends the planar sections only


FAKE = '''
"""A report plug-in of a thread GraspZoo does not have."""
THREAD = "fake"
CLAIM_EXAMPLES = ("score",)


def recognises(t):
    return "test/score" in (t.user_attrs.get("test") or {})


def claim_metric(metric):
    return metric == "score"


def section(spec, rows, out_dir, kit):
    lines = ["## Fake scores", ""]
    for k, ts in rows:
        lines.append(f"{k}: seeds {[kit.seed_of(t) for t in ts]}, converged {kit.converged(ts)}")
    verdict = kit.claim_verdict({"diff": 0.1, "lo": 0.05, "hi": 0.2, "p": 0.01})
    return lines + ["", f"verdict: {verdict}", ""] + kit.supplements(rows) + kit.curves(rows, [])
'''

FAKE_EXTRA = '''
THREAD = "fake_extra"
EXTENDS = "fake"


def supplement(rows, out_dir):
    return ["## Extra", "", f"{len(rows)} rows", ""]
'''


def test_a_thread_added_to_the_registry_reports_its_studies(tmp_path, monkeypatch):
    import optuna

    from zoo.sweep import load_spec, write_report

    (tmp_path / "fake_report.py").write_text(textwrap.dedent(FAKE))
    (tmp_path / "fake_extra.py").write_text(textwrap.dedent(FAKE_EXTRA))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(zoo.registry, "REPORTS", {**zoo.registry.REPORTS, "fake": "fake_report", "fake_extra": "fake_extra"})
    spec_path = tmp_path / "fake.yaml"
    spec_path.write_text(yaml.safe_dump({
        "study": "fake", "metric": "val/score", "test": True,
        "sampler": {"type": "repeat", "seeds": [0, 1], "configs": [{"name": "one"}, {"name": "two"}]},
        "claims": [{"a": "two", "b": "one", "metric": "score"}], "sizes": {"smoke": []}}))
    spec = load_spec(spec_path)                 # "score" is a claim metric because the fake plug-in says so
    assert spec.claims[0]["metric"] == "score"
    study = optuna.create_study(study_name="fake", direction="maximize")
    for c in (0, 1):
        for s in (0, 1):
            study.add_trial(_trial(tmp_path, f"{c}-{s}", test={"test/score": 0.5}, config=c, seed=s))
    md = write_report(study, tmp_path / "report", spec).read_text()
    body = md.split("## Fake scores", 1)[1]
    assert "one: seeds [0, 1], converged 2/2" in body and "verdict: supported (a > b)" in body
    assert body.index("## Extra") < body.index("## Curves") and "2 rows" in body
    assert "## Test accuracy over seeds" not in md and "## Test mAP over seeds" not in md
    assert (tmp_path / "report" / "learning_curves.png").is_file()
    # without the plug-in the same spec is refused: zoo.sweep itself knows no "score"
    monkeypatch.setattr(zoo.registry, "REPORTS", {k: v for k, v in zoo.registry.REPORTS.items() if not k.startswith("fake")})
    with pytest.raises(ConfigError, match=r"claims\[0\]\.metric.*such as iou_0\.25, .* or instance_map, got 'score'"):
        load_spec(spec_path)


def test_a_broken_registry_entry_is_named(tmp_path, monkeypatch):
    from zoo.sweep import plugins

    (tmp_path / "half_report.py").write_text('THREAD = "half"\n\ndef recognises(t):\n    return False\n')
    (tmp_path / "wrong_report.py").write_text('THREAD = "other"\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    for entry, error, words in (({"half": "half_report"}, TypeError, "the module defines no section()"),
                                ({"wrong": "wrong_report"}, TypeError, "the module's THREAD is 'other', not 'wrong'"),
                                ({"gone": "no_such_report_module"}, ImportError, "the report plug-in cannot be imported")):
        monkeypatch.setattr(zoo.registry, "REPORTS", entry)
        (name, module), = entry.items()
        with pytest.raises(error, match=re.escape(f"zoo.registry.REPORTS[{name!r}] = {module!r}: {words}")):
            plugins.plugins()


def _tog_rows(tmp_path: Path):
    rows = []
    for c, name in enumerate(("v1", "v2")):
        ts = []
        for s in (0, 1):
            t = _trial(tmp_path, f"{name}-{s}", test={"test/instance_map": 0.5 + 0.5 * c}, config=c, seed=s)
            with open(t.user_attrs["run_dir"] + "/test_items.csv", "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(["item", "id", "instance_id", "class_name", "task_name", "score", "label", "stage2"])
                for i in range(4):      # v2 ranks each instance's positive first (AP 1), v1 second (AP 1/2)
                    w.writerow([2 * i, f"i{i}/a", f"i{i}", "mug", "pour", 0.9, int(c == 1), ""])
                    w.writerow([2 * i + 1, f"i{i}/b", f"i{i}", "mug", "pour", 0.1, int(c == 0), ""])
            t.user_attrs["test_items"] = t.user_attrs["run_dir"] + "/test_items.csv"
            t.number = 2 * c + s        # the section keys trials by number, as a study numbers them
            ts.append(t)
        rows.append((name, ts))
    return rows


def test_old_import_paths_warn_and_give_the_moved_objects(tmp_path):
    import zoo.planar.report as planar
    import zoo.sim.report as sim
    import zoo.sweep.seeds as seeds
    import zoo.sweep.spec as spec_module
    import zoo.sweep.tog_seeds as tog_seeds
    import zoo.tog.report as tog

    with pytest.warns(DeprecationWarning, match=r"zoo\.sweep\.tog_seeds\.trial_maps moved to zoo\.tog\.report\.trial_maps"):
        from zoo.sweep.tog_seeds import trial_maps
    assert trial_maps is tog.trial_maps
    for name in ("TOG_FIELDS", "MAP_METRICS", "N_BOOT", "is_tog_items", "read_tog_items", "instance_bootstrap",
                 "bootstrap_draws", "tog_metric"):
        with pytest.warns(DeprecationWarning, match=f"tog_seeds.{name} moved to zoo.tog.report.{name}"):
            assert getattr(tog_seeds, name) is getattr(tog, name)
    with pytest.warns(DeprecationWarning, match="moved to zoo.sweep.seeds.claim_verdict"):
        assert tog_seeds.claim_verdict is seeds.claim_verdict
    for name in ("read_items", "seed_note", "TEST_COLUMNS", "N_BOOT", "CLAIM_HEADER"):
        with pytest.warns(DeprecationWarning, match=f"seeds.{name} moved to zoo.planar.report.{name}"):
            assert getattr(seeds, name) is getattr(planar, name)
    with pytest.warns(DeprecationWarning, match="seeds.sim_section moved to zoo.sim.report.sim_section"):
        assert seeds.sim_section is sim.sim_section
    with pytest.warns(DeprecationWarning, match="spec.TOG_CLAIM_METRICS moved to zoo.tog.report.MAP_METRICS"):
        assert spec_module.TOG_CLAIM_METRICS == tog.MAP_METRICS and "instance_map_stage2" in tog.MAP_METRICS
    with pytest.warns(DeprecationWarning, match="spec.test_column moved to zoo.planar.report.test_column"):
        assert spec_module.test_column("iou_0.30_angle_15") == "acc_iou30_ang15"
    with pytest.raises(AttributeError, match="has no attribute 'nope'"):
        seeds.nope  # noqa: B018
    # the old signatures: claim_verdicts(claims, results[, alpha]) and tog_section(spec, rows, seed_of, converged, charts)
    r = {"diff": 0.1, "lo": 0.05, "hi": 0.2, "p": 0.01, "null": 0.0}
    with pytest.warns(DeprecationWarning, match="seeds.claim_verdicts moved to zoo.planar.report.claim_verdicts"):
        old = seeds.claim_verdicts([{"metric": "iou_0.25"}, {"metric": "drop_0.25_0.45"}], [dict(r), dict(r)])
    assert old == planar.claim_verdicts([{"metric": "iou_0.25"}, {"metric": "drop_0.25_0.45"}], [dict(r), dict(r)],
                                        seeds.claim_verdict) == ["supported (a > b)", "contradicted (b drops less)"]
    rows = _tog_rows(tmp_path)
    spec = type("S", (), {"metric": "val/score", "claims": [{"name": "v2 beats v1", "a": "v2", "b": "v1", "metric": "instance_map"}]})()
    with pytest.warns(DeprecationWarning, match="tog_seeds.tog_section moved to zoo.tog.report.tog_section"):
        lines = tog_seeds.tog_section(spec, rows, lambda t: t.params["seed"], lambda ts: "2/2", lambda rs: ["## charts"])
    claim = next(line for line in lines if line.startswith("| v2 beats v1"))
    assert "| 4 | 1.000 | 0.500 | +0.500 [+0.500, +0.500]" in claim and claim.endswith("| supported (a > b) |")
    assert lines[-1] == "## charts"
