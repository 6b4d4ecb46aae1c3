"""provenance.json in every run folder (zoo/provenance.py), the commits of a study's trials in its
report, and ``zoo repro RUN``: a run trained again from its record and compared with it."""
import csv
import hashlib
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from zoo import provenance
from zoo.cli import main

ROOT = Path(__file__).resolve().parent.parent
TINY = ["trainer=debug", "callbacks=minimal", "data.n_train=4", "data.n_val=2", "data.n_test=2", "data.batch_size=2",
        "data.num_workers=0", "data.image_size=96"]
FIELDS = {"verb", "start", "code", "python", "packages", "torch", "env", "cpu", "cpu_count", "gpus", "platform", "hostname",
          "cwd", "argv", "command"}


def _check_record(run: Path, verb: str) -> dict:
    """The run's provenance.json has every field, the commit of this checkout and the diff's hash."""
    rec = json.loads((run / "provenance.json").read_text())
    assert FIELDS <= set(rec) and rec["verb"] == verb
    code = rec["code"]
    assert code["git"] is True and code["source"] == str(ROOT)
    assert re.fullmatch(r"[0-9a-f]{40}", code["commit"])
    assert subprocess.run(["git", "-C", str(ROOT), "cat-file", "-e", code["commit"] + "^{commit}"]).returncode == 0
    assert isinstance(code["dirty"], bool) and code["version"] == "0.1.0"
    if code["diff_file"]:                                   # the diff kept beside the record is the hashed one
        diff = (run / code["diff_file"]).read_bytes()
        assert hashlib.sha256(diff).hexdigest() == code["diff_sha256"] and len(diff) == code["diff_bytes"] <= provenance.MAX_DIFF
    assert code["dirty"] == (code["diff_bytes"] > 0)
    assert set(rec["packages"]) == set(provenance.PACKAGES)
    import torch

    assert rec["packages"]["torch"] == torch.__version__.split("+")[0] or rec["packages"]["torch"] == torch.__version__
    assert rec["packages"]["hydra-core"] and rec["packages"]["lightning"]
    assert isinstance(rec["torch"]["threads"], int) and isinstance(rec["torch"]["interop_threads"], int)
    assert "OMP_NUM_THREADS" in rec["env"] and rec["env"]["OMP_NUM_THREADS"] == os.environ.get("OMP_NUM_THREADS")
    assert rec["cpu"] and rec["hostname"] and rec["python"] == ".".join(map(str, sys.version_info[:3]))
    assert rec["start"][:4].isdigit() and "T" in rec["start"]
    return rec


def test_record_fields_absent_package_and_a_second_write(tmp_path, monkeypatch):
    monkeypatch.setitem(provenance.PACKAGES, "not-a-library", ("graspzoo-no-such-distribution",))
    run = tmp_path / "run"
    run.mkdir()
    assert provenance.write(run, "fit", ["zoo", "fit", "model=ggcnn"]) == run / "provenance.json"
    rec = _check_record(run, "fit")
    assert rec["packages"]["not-a-library"] is None                 # an absent library is null
    assert rec["argv"] == ["zoo", "fit", "model=ggcnn"] and rec["command"] == "zoo fit model=ggcnn"
    provenance.write(run, "fit", ["zoo", "fit", "resume=run"])      # a resume: the first record stays, the new one follows
    again = json.loads((run / "provenance.json").read_text())
    assert again["argv"] == rec["argv"] and [r["argv"] for r in again["later"]] == [["zoo", "fit", "resume=run"]]


def test_no_git_or_no_checkout_records_the_package_version_and_never_fails(tmp_path, monkeypatch):
    state, diff = provenance.git_state(tmp_path)                    # a folder that is no git checkout
    assert state["git"] is False and state["commit"] is None and state["version"] == "0.1.0" and diff is None
    monkeypatch.setattr(provenance.shutil, "which", lambda name: None)
    with pytest.warns(UserWarning, match="git is not installed"):
        assert provenance.write(tmp_path, "test") is not None
    rec = json.loads((tmp_path / "provenance.json").read_text())
    assert rec["code"]["commit"] is None and rec["code"]["version"] == "0.1.0" and rec["gpus"] is None
    missing = tmp_path / "gone" / "deeper"                          # an unwritable destination: a warning, no error
    with pytest.warns(UserWarning, match="could not write"):
        assert provenance.write(missing, "fit") is None


def test_commits_section_lists_each_code_state_and_warns_when_they_differ(tmp_path):
    def record(name: str, commit: str | None, dirty: bool = False) -> str:
        run = tmp_path / name
        run.mkdir()
        code = {"commit": commit, "dirty": dirty, "diff_sha256": "ab" * 32 if dirty else hashlib.sha256(b"").hexdigest(),
                "version": "0.1.0"}
        (run / "provenance.json").write_text(json.dumps({"code": code}))
        return str(run)

    same = {0: record("a", "1" * 40), 1: record("b", "1" * 40)}
    lines, summary, warning = provenance.commits_section(same)
    assert warning is None and "| `1111111111` | 0-1 |" in lines and summary == "trials ran at 1111111111 (trials 0-1)"
    mixed = {**same, 2: record("c", "2" * 40, dirty=True), 3: str(tmp_path / "missing"), 4: record("d", None)}
    lines, summary, warning = provenance.commits_section(mixed)
    assert "3 code states" in warning and "1111111111 (trials 0-1)" in warning
    assert "2222222222+dirty(diff abababab) (trials 2)" in warning and "version 0.1.0 (trials 4)" in warning
    assert any("Trials 3 have no provenance.json" in ln for ln in lines)


def test_compare_csv_and_values_find_the_first_difference(tmp_path):
    rows = [["epoch", "step", "train/loss", "val/acc"], ["0", "0", "0.5", ""], ["0", "1", "", "0.25"], ["1", "2", "0.4", ""]]
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    for path, data in ((a, rows), (b, rows[:3] + [["1", "2", "0.40000001", ""]])):
        with open(path, "w", newline="") as f:
            csv.writer(f).writerows(data)
    assert provenance.compare_csv(a, a, "m.csv") is None
    diff = provenance.compare_csv(a, b, "m.csv")
    assert (diff["epoch"], diff["step"], diff["key"], diff["recorded"], diff["new"]) == ("1", "2", "train/loss", "0.4", "0.40000001")
    assert diff.line() == "m.csv: first difference at epoch 1, step 2, row 3, train/loss: recorded 0.4, new 0.40000001"
    assert provenance.compare_csv(a, tmp_path / "none.csv", "m.csv")["new"] == "absent"
    assert provenance.compare_values({"val": {"acc": 0.5, "loss": float("nan")}}, {"val": {"acc": 0.5, "loss": float("nan")}}, "s") is None
    d = provenance.compare_values({"val": {"acc": 0.5}, "epochs": 2}, {"val": {"acc": 0.5000001}, "epochs": 2}, "s")
    assert (d["key"], d["recorded"], d["new"]) == ("val.acc", 0.5, 0.5000001)
    rows = provenance.side_by_side({"code": {"commit": "a"}, "packages": {"torch": "2.4"}}, {"code": {"commit": "b"}, "packages": {"torch": "2.4"}})
    marks = {k: differs for k, _, _, differs in rows}
    assert marks["commit"] is True and marks["torch"] is False
    assert all(r[1] == "(unrecorded)" and r[3] for r in provenance.side_by_side(None, {"code": {}}))


@pytest.fixture(scope="module")
def tiny_fit(tmp_path_factory):
    """A 2-epoch fit of the smallest config that tests its best checkpoint (metrics.csv, fit_summary.json,
    test_metrics.json, test_items.csv)."""
    run = tmp_path_factory.mktemp("fit") / "run"
    assert main(["fit", *TINY, "trainer.max_epochs=2", "test_best=true", f"run_dir={run}"]) == 0
    return run


@pytest.mark.timeout(900)
def test_every_run_folder_kind_records_its_provenance(tiny_fit, tmp_path, capsys):
    _check_record(tiny_fit, "fit")
    last = tiny_fit / "checkpoints" / "last.ckpt"
    assert main(["test", f"ckpt={last}", *TINY, f"run_dir={tmp_path / 'test'}"]) == 0
    _check_record(tmp_path / "test", "test")

    pytest.importorskip("pybullet")
    assert main(["simulate", f"ckpt={last}", "objects=[synthetic/box/0]", "attempts=1", "grasps_per_object=1",
                 f"run_dir={tmp_path / 'simulate'}"]) == 0
    _check_record(tmp_path / "simulate", "simulate")

    assert main(["classify", "data=synthetic_objects", "data.n_per_class=3", "objects.n_points=150", "model.bins=4",
                 "model.k=1", "eval.protocol=cv", "eval.folds=3", "progress=false", "plot=false",
                 f"run_dir={tmp_path / 'classify'}"]) == 0
    _check_record(tmp_path / "classify", "classify")

    assert main(["plan", "pipeline.affordance=oracle", "pipeline.scorer=oracle", "scenes.classes=[mug]", "scenes.instances=1",
                 "scenes.n_points=1024", "scenes.grasps_per_instance=16", "scenes.tasks=[pour]", "planner.n_candidates=32",
                 "images=0", "progress=false", f"run_dir={tmp_path / 'plan'}"]) == 0
    _check_record(tmp_path / "plan", "plan")

    spec = {"base": ["model=ggcnn"], "metric": "val/loss", "direction": "minimize", "pruner": {"type": "none"},
            "sizes": {"smoke": [*TINY, "trainer.limit_train_batches=1", "logger=none"], "full": ["trainer=gpu"]},
            "space": {"model.optim.lr": {"type": "categorical", "choices": [0.001]}}, "sampler": {"type": "grid"}, "trials": 1}
    path = tmp_path / "sweeps" / "prov.yaml"
    path.parent.mkdir()
    path.write_text(yaml.safe_dump(spec))
    assert main(["sweep", str(path)]) == 0
    trial = tmp_path / "sweeps" / "runs" / "prov" / "trial-0000"
    rec = _check_record(trial, "fit")
    capsys.readouterr()
    assert main(["sweep", "report", str(path)]) == 0               # the report names the commit the trial ran at
    out = capsys.readouterr().out
    assert f"zoo sweep report: trials ran at {rec['code']['commit'][:10]}" in out
    md = (tmp_path / "sweeps" / "reports" / "prov" / "report.md").read_text()
    assert "## Code" in md and f"| `{rec['code']['commit'][:10]}" in md


def _first_csv_difference(a: Path, b: Path) -> tuple[str, str, str]:
    with open(a, newline="") as fa, open(b, newline="") as fb:
        for ra, rb in zip(csv.DictReader(fa), csv.DictReader(fb)):
            for k in ra:
                if ra[k] != rb.get(k):
                    return ra["epoch"], ra["step"], k
    raise AssertionError("no difference")


@pytest.mark.timeout(600)
def test_repro_of_a_tiny_fit_is_identical_bit_for_bit(tiny_fit, tmp_path, capsys):
    out = tmp_path / "again"
    capsys.readouterr()
    assert main(["repro", str(tiny_fit), f"out={out}"]) == 0
    text = capsys.readouterr().out
    for name in ("logs/metrics.csv", "test_items.csv", "fit_summary.json", "test_metrics.json"):
        assert f"{name}: identical" in text
    assert (out / "logs" / "metrics.csv").read_bytes() == (tiny_fit / "logs" / "metrics.csv").read_bytes()
    assert "zoo repro: identical" in text and re.search(r"\n  torch +\S+ +\S+\n", text)     # versions side by side
    record = json.loads((out / "repro.json").read_text())
    assert record["identical"] is True and record["of"] == str(tiny_fit)
    _check_record(out, "fit")                                       # the re-run records its own provenance
    assert main(["repro", str(tiny_fit), f"out={out}"]) == 2       # a folder that holds files is refused
    assert "out:" in capsys.readouterr().err
    assert main(["repro", str(tmp_path / "nowhere")]) == 2


@pytest.mark.timeout(600)
def test_repro_names_the_first_epoch_a_changed_library_moves(tiny_fit, tmp_path):
    """The re-run's process has an Adam that doubles the learning rate from its third step (the first
    of epoch 1): code the record does not show; repro exits 1 naming where the curve first moves."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(
        "import torch\n"
        "_step = torch.optim.Adam.step\n"
        "def step(self, *args, **kwargs):\n"
        "    self._zoo_test_steps = getattr(self, '_zoo_test_steps', 0) + 1\n"
        "    if self._zoo_test_steps == 3:\n"
        "        for group in self.param_groups:\n"
        "            group['lr'] *= 2\n"
        "    return _step(self, *args, **kwargs)\n"
        "torch.optim.Adam.step = step\n")
    out = tmp_path / "changed"
    env = {**os.environ, "PYTHONPATH": f"{site}{os.pathsep}{ROOT}", "OMP_NUM_THREADS": "1"}
    res = subprocess.run([sys.executable, "-m", "zoo", "repro", str(tiny_fit), f"out={out}"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=500)
    assert res.returncode == 1, res.stdout[-2000:] + res.stderr[-3000:]
    epoch, step, key = _first_csv_difference(tiny_fit / "logs" / "metrics.csv", out / "logs" / "metrics.csv")
    assert epoch == "1"                                             # epoch 0 is untouched
    line = next(ln for ln in res.stdout.splitlines() if ln.startswith("logs/metrics.csv:"))
    assert f"first difference at epoch {epoch}, step {step}" in line and f", {key}: recorded " in line
    assert "zoo repro: different: logs/metrics.csv: first difference" in res.stdout
    record = json.loads((out / "repro.json").read_text())
    assert record["identical"] is False and record["compared"]["logs/metrics.csv"]["epoch"] == epoch


def test_compare_csv_over_the_first_epochs_only(tmp_path):
    """``epochs=K`` compares only the rows of epochs below K; a column first logged later is no difference."""
    head = ["epoch", "step", "train/loss", "val/acc", "test/acc"]
    rows = [head, ["0", "1", "0.5", "", ""], ["0", "1", "", "0.25", ""], ["1", "3", "0.4", "", ""], ["1", "3", "", "", "0.7"]]
    a, b, c = tmp_path / "a.csv", tmp_path / "b.csv", tmp_path / "c.csv"
    with open(a, "w", newline="") as f:
        csv.writer(f).writerows(rows)
    with open(b, "w", newline="") as f:                             # a re-run stopped after epoch 0: no test column
        csv.writer(f).writerows([r[:4] for r in rows[:3]])
    assert provenance.compare_csv(a, b, "m.csv", epochs=1) is None
    assert provenance.compare_csv(a, b, "m.csv")["key"] == "test/acc"          # the full comparison sees the missing column
    d = provenance.compare_csv(a, b, "m.csv", epochs=2)                         # epoch 1 is missing from the re-run
    assert (d["epoch"], d["row"], d["key"], d["recorded"], d["new"]) == ("1", 3, "(row)", "present", "absent")
    with open(c, "w", newline="") as f:                             # epoch 0's validation moved, and a new column holds a value
        csv.writer(f).writerows([head[:4] + ["val/new"], ["0", "1", "0.5", "", "1"], ["0", "1", "", "0.5", ""]])
    d = provenance.compare_csv(a, c, "m.csv", epochs=1)
    assert (d["epoch"], d["row"], d["key"], d["recorded"], d["new"]) == ("0", 1, "val/new", "(no column)", "1")
    assert provenance.compare_csv(c, a, "m.csv", epochs=1)["new"] == "(no column)"


@pytest.mark.timeout(600)
def test_repro_of_the_first_epoch_stops_there_with_the_schedule_unchanged(tiny_fit, tmp_path, capsys):
    out = tmp_path / "first"
    capsys.readouterr()
    assert main(["repro", str(tiny_fit), f"out={out}", "epochs=1"]) == 0
    text = capsys.readouterr().out
    assert "logs/metrics.csv: identical over the first 1 epoch" in text
    assert "zoo repro: identical (compared the first 1 epoch only)" in text
    skipped = next(ln for ln in text.splitlines() if ln.startswith("not compared"))
    assert all(name in skipped for name in ("test_items.csv", "fit_summary.json", "test_metrics.json"))
    with open(out / "logs" / "metrics.csv", newline="") as f:
        assert {r["epoch"] for r in csv.DictReader(f)} == {"0"}      # it stopped after epoch 0 ...
    assert yaml.safe_load((out / "config.yaml").read_text())["trainer"]["max_epochs"] == 2   # ... with the run's schedule
    assert not (out / "test_metrics.json").exists()
    record = json.loads((out / "repro.json").read_text())
    assert record["identical"] is True and record["epochs"] == 1 and "fit_summary.json" in record["not_compared"]
    for bad in ("epochs=0", "epochs=two", "epochs=1.5"):
        assert main(["repro", str(tiny_fit), f"out={tmp_path / 'bad'}", bad]) == 2
        assert "epochs:" in capsys.readouterr().err


@pytest.mark.timeout(600)
def test_repro_of_the_first_epoch_names_a_difference_inside_it(tiny_fit, tmp_path, monkeypatch, capsys):
    """Adam doubles the learning rate from its second step (inside epoch 0): with epochs=1 the re-run
    still differs, at epoch 0's validation, the first row that step changes."""
    import torch

    step = torch.optim.Adam.step

    def changed(self, *args, **kwargs):
        self._zoo_test_steps = getattr(self, "_zoo_test_steps", 0) + 1
        if self._zoo_test_steps == 2:
            for group in self.param_groups:
                group["lr"] *= 2
        return step(self, *args, **kwargs)

    monkeypatch.setattr(torch.optim.Adam, "step", changed)
    out = tmp_path / "changed"
    capsys.readouterr()
    assert main(["repro", str(tiny_fit), f"out={out}", "epochs=1"]) == 1
    text = capsys.readouterr().out
    with open(tiny_fit / "logs" / "metrics.csv", newline="") as fa, open(out / "logs" / "metrics.csv", newline="") as fb:
        first = next((ra["epoch"], ra["step"], k) for ra, rb in zip(csv.DictReader(fa), csv.DictReader(fb))
                     for k in ra if ra[k] != rb.get(k, ""))
    assert first[0] == "0" and first[2].startswith("val/")
    line = next(ln for ln in text.splitlines() if ln.startswith("logs/metrics.csv:"))
    assert f"first difference at epoch 0, step {first[1]}" in line and f", {first[2]}: recorded " in line
    assert "zoo repro: different (compared the first 1 epoch only): logs/metrics.csv: first difference at epoch 0" in text
    assert json.loads((out / "repro.json").read_text())["compared"]["logs/metrics.csv"]["epoch"] == "0"
