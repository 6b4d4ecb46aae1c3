"""``logger=wandb`` (the ``wandb`` extra), offline: a fit logs its run, metrics and config into the run
folder's offline W&B run, and each trial of a sweep gets a W&B run of its own."""
import json
from pathlib import Path

import pytest
import yaml

pytest.importorskip("wandb", reason="the wandb extra (pip install -e '.[wandb]') is not installed")

from test_run_errors import TINY, zoo   # noqa: E402


@pytest.fixture
def offline(tmp_path, monkeypatch):
    for var, sub in (("WANDB_DIR", "wandb-dir"), ("WANDB_CONFIG_DIR", "wandb-config"), ("WANDB_CACHE_DIR", "wandb-cache"),
                     ("WANDB_DATA_DIR", "wandb-data")):
        (tmp_path / sub).mkdir()
        monkeypatch.setenv(var, str(tmp_path / sub))
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    monkeypatch.delenv("WANDB_API_KEY", raising=False)


def _offline_runs(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("offline-run-*") if p.is_dir())


def _records(path: Path):
    """The protobuf records of an offline run's ``run-*.wandb`` file (W&B's transaction log: a 7-byte
    header, then LevelDB-log framing: 32 KiB blocks of chunks ``crc32 (4) | length (2) | type (1)``,
    type 1 a whole record, 2 / 3 / 4 its first / middle / last part), parsed by W&B's own messages."""
    import struct

    from wandb.proto import wandb_internal_pb2 as pb

    raw, block = path.read_bytes(), 32768
    assert raw[:4] == b":W&B", raw[:8]
    pos, part = 7, b""
    while pos + 7 <= len(raw):
        left = block - pos % block
        if left < 7:
            pos += left                 # a block's tail too short for a chunk header is padding
            continue
        _, n, kind = struct.unpack("<IHB", raw[pos:pos + 7])
        if n == 0 and kind == 0:
            pos += left
            continue
        part += raw[pos + 7:pos + 7 + n]
        pos += 7 + n
        if kind in (1, 4):
            record = pb.Record()
            record.ParseFromString(part)
            part = b""
            yield record


def _logged(run: Path) -> tuple:
    """``(run record, config, history rows)`` of an offline run folder, read from its ``.wandb`` file."""
    files = list(run.glob("run-*.wandb"))
    assert len(files) == 1, sorted(p.name for p in run.iterdir())
    header, config, history = None, {}, []
    for r in _records(files[0]):
        kind = r.WhichOneof("record_type")
        if kind == "run":
            header = r.run
        elif kind == "config":
            config.update({u.key: json.loads(u.value_json) for u in r.config.update})
        elif kind == "history":
            history.append({"/".join(i.nested_key) or i.key: json.loads(i.value_json) for i in r.history.item})
    return header, config, history


def test_a_fit_logs_run_metrics_and_config_offline(tmp_path, offline):
    run_dir = tmp_path / "run"
    res = zoo("fit", *[a for a in TINY if not a.startswith("logger=")], "logger=wandb", f"run_dir={run_dir}", "name=wandb-smoke")
    assert res.returncode == 0, res.stderr[-3000:]
    runs = _offline_runs(run_dir / "wandb")
    assert len(runs) == 1, runs                               # inside the run folder
    header, config, history = _logged(runs[0])
    assert header.display_name == "wandb-smoke" and header.project == "graspzoo"      # the run, by its name=
    assert config["input_mode"] == "depth" and "lr" in config["optim"]                # the model's hyper-parameters
    logged = [row["val/loss"] for row in history if "val/loss" in row]
    assert logged and all("epoch" in row for row in history if "val/loss" in row)
    csv = (run_dir / "logs" / "metrics.csv").read_text().splitlines()
    column = csv[0].split(",").index("val/loss")                                       # the CSV log is kept beside it
    values = [float(ln.split(",")[column]) for ln in csv[1:] if ln.split(",")[column]]
    assert values[-1] == pytest.approx(logged[-1], rel=1e-6)


@pytest.mark.timeout(600)
def test_each_trial_of_a_sweep_logs_its_own_offline_run(tmp_path, offline):
    space = {"model.optim.lr": {"type": "float", "low": 1e-4, "high": 1e-2, "log": True}}
    spec = {"study": "wandb_smoke", "base": ["model=ggcnn", "logger=wandb"], "metric": "val/loss", "direction": "minimize",
            "pruner": {"type": "none"}, "sampler": {"type": "tpe", "seed": 0}, "space": space, "trials": 2,
            "sizes": {"smoke": ["trainer=debug", "trainer.limit_train_batches=1", "callbacks=minimal", "data.n_train=4",
                                "data.n_val=2", "data.n_test=2", "data.batch_size=2", "data.num_workers=0",
                                "data.image_size=96"], "full": ["trainer=gpu"]}}
    path = tmp_path / "wandb_smoke.yaml"
    path.write_text(yaml.safe_dump(spec))
    res = zoo("sweep", path)
    assert res.returncode == 0, res.stderr[-3000:]
    runs = _offline_runs(tmp_path / "runs")
    assert len(runs) == 2, runs
    lrs = []
    for run in runs:
        assert "trial-" in str(run)
        _, config, history = _logged(run)
        assert any("val/loss" in row for row in history), history
        lrs.append(config["optim"]["lr"])
    assert len(set(lrs)) == 2, lrs                            # one run per trial, each with its own configuration
