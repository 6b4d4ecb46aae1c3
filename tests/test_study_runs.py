"""Study runs (issue 18): the plateau early-stopping rule, per-image test results of a trial's best
checkpoint (test_best / spec ``test: true``), the fixed test split of a seed study, and named repeat
configurations that switch the model group."""
import csv
import json
import math
from pathlib import Path
from types import SimpleNamespace

import pytest
from omegaconf import OmegaConf
import torch
import yaml

from zoo.callbacks import Plateau
from zoo.errors import ConfigError


def _feed(cb: Plateau, values, sanity: bool = False):
    """Run ``cb`` over validations that log ``values`` (one per epoch); the epoch index it stopped after, or None."""
    trainer = SimpleNamespace(sanity_checking=sanity, callback_metrics={}, current_epoch=0, should_stop=False,
                              is_global_zero=True)
    for epoch, v in enumerate(values):
        trainer.current_epoch = epoch
        trainer.callback_metrics = {"val/acc": torch.tensor(v)}
        cb.on_validation_end(trainer, None)
        if trainer.should_stop:
            return epoch
    return None


def test_plateau_stops_when_the_last_three_span_less_than_one_point():
    cb = Plateau(monitor="val/acc", min_delta=0.01, patience=3, min_epochs=1)
    #            rising ....................  then level for 5 validations, the last 3 within 0.009
    stopped = _feed(cb, [0.10, 0.30, 0.50, 0.600, 0.607, 0.603, 0.605, 0.609, 0.70])
    assert stopped == 7 and cb.converged and cb.stopped_epoch == 7
    assert [h[1] for h in cb.history] == pytest.approx([0.10, 0.30, 0.50, 0.600, 0.607, 0.603, 0.605, 0.609])


def test_plateau_needs_a_span_below_min_delta_not_equal_to_it():
    cb = Plateau(min_delta=0.01, patience=3)
    assert _feed(cb, [0.5, 0.51, 0.5, 0.51, 0.5]) is None         # span exactly 0.01 each time
    assert not cb.converged and cb.stopped_epoch is None
    assert cb.plateaued([0.504, 0.502, 0.5, 0.505, 0.509]) and not cb.plateaued([0.5, 0.505, 0.509])  # 5 values for the trend
    assert Plateau(min_delta=0.01, patience=3, trend_window=3).plateaued([0.5, 0.505, 0.509])


@pytest.mark.parametrize("lo, hi", [(0.464, 0.474), (0.29, 0.30), (0.57, 0.58), (0.1, 0.11), (0.83, 0.84)])
def test_plateau_rejects_a_span_of_exactly_one_point_whatever_the_floats(lo, hi):
    """0.474 - 0.464 < 0.01 in floating point; the rule counts in millionths, so it is no plateau."""
    cb = Plateau(min_delta=0.01, patience=3, trend_window=3)
    assert not cb.plateaued([lo, hi, lo]) and not cb.plateaued([hi, lo, hi])
    assert _feed(Plateau(min_delta=0.01, patience=3, trend_window=3), [lo, hi, lo, hi, lo, hi]) is None


def test_plateau_rejects_a_curve_still_rising_below_min_delta_per_step():
    """0.4 points per validation: every 3 span 0.8 points (the old rule stopped), the trend over 5 rises 1.6."""
    rising = [0.400 + 0.004 * i for i in range(12)]
    cb = Plateau(min_delta=0.01, patience=3, trend_window=5)
    assert _feed(cb, rising) is None and not cb.converged
    ok, why = cb.check(rising)
    assert not ok and why.startswith("rising")
    assert Plateau(min_delta=0.01, patience=3, trend_window=3).plateaued(rising)      # what the span alone passes
    falling = [0.50 - 0.004 * i for i in range(6)]                  # past its best: stopping is fine
    assert Plateau(min_delta=0.01, patience=3, trend_window=5).plateaued(falling)


def test_plateau_waits_while_the_learning_rate_is_above_its_share_of_the_start():
    from zoo.callbacks import cosine_lr_ratio

    cb = Plateau(min_delta=0.01, patience=3, lr_fraction=0.25)
    flat = [0.6] * 6
    assert not cb.plateaued(flat, lr_ratio=0.5) and cb.plateaued(flat, lr_ratio=0.25) and cb.plateaued(flat)
    assert not cb.check(flat, lr_ratio=0.3)[0] and "learning rate" in cb.check(flat, lr_ratio=0.3)[1]
    # a 40-epoch cosine reaches a quarter of its start after epoch index 26 (the 27th epoch)
    first = min(e for e in range(40) if cosine_lr_ratio(e, 40) <= 0.25)
    assert first == 26 and cosine_lr_ratio(39, 40) == pytest.approx(0.0) and cosine_lr_ratio(19, 40) == pytest.approx(0.5)
    assert cosine_lr_ratio(39, 40, min_lr_ratio=0.1) == pytest.approx(0.1)


def test_plateau_waits_for_min_epochs_and_ignores_the_sanity_check():
    cb = Plateau(min_delta=0.01, patience=3, min_epochs=5)
    assert _feed(cb, [0.2, 0.2, 0.2, 0.2, 0.2, 0.2]) == 4           # flat from the start: stops after epoch 5 (index 4)
    cb = Plateau(patience=2)
    assert _feed(cb, [0.0], sanity=True) is None and cb.history == []


def test_plateau_history_survives_a_resume(tmp_path):
    cb = Plateau(patience=3, dirpath=str(tmp_path), trend_window=3)
    assert _feed(cb, [0.1, 0.4, 0.60]) is None
    resumed = Plateau(patience=3, dirpath=str(tmp_path), trend_window=3)
    resumed.load_state_dict(cb.state_dict())
    trainer = SimpleNamespace(sanity_checking=False, callback_metrics={"val/acc": torch.tensor(0.601)}, current_epoch=3,
                              should_stop=False, is_global_zero=True)
    resumed.on_validation_end(trainer, None)
    assert not trainer.should_stop                                  # 0.4, 0.60, 0.601 span 0.2
    trainer.current_epoch, trainer.callback_metrics = 4, {"val/acc": torch.tensor(0.604)}
    resumed.on_validation_end(trainer, None)
    assert trainer.should_stop and resumed.converged               # 0.60, 0.601, 0.604
    resumed.on_fit_end(trainer, None)
    rec = json.loads((tmp_path / "convergence.json").read_text())
    assert rec["converged"] is True and rec["stopped_epoch"] == 4 and len(rec["history"]) == 5
    assert rec["rule"] == {"monitor": "val/acc", "min_delta": 0.01, "patience": 3, "min_epochs": 1,
                           "trend_window": 3, "lr_fraction": 0.25}
    assert [h["lr_ratio"] for h in rec["history"]] == [None] * 5      # no schedule: the lr condition is skipped


def test_plateau_refuses_bad_settings_and_a_metric_not_logged():
    with pytest.raises(ConfigError, match="callbacks.plateau.patience"):
        Plateau(patience=1)
    with pytest.raises(ConfigError, match="callbacks.plateau.min_delta"):
        Plateau(min_delta=0)
    with pytest.raises(ConfigError, match="callbacks.plateau.trend_window"):
        Plateau(patience=3, trend_window=2)
    with pytest.raises(ConfigError, match="callbacks.plateau.lr_fraction"):
        Plateau(lr_fraction=0)
    cb = Plateau(monitor="val/nope")
    trainer = SimpleNamespace(sanity_checking=False, callback_metrics={"val/acc": torch.tensor(0.1)}, current_epoch=0,
                              should_stop=False)
    with pytest.raises(ConfigError, match="val/nope"):
        cb.on_validation_end(trainer, None)


def test_plateau_stops_a_lightning_run(tmp_path):
    """A real Trainer: a module whose val/acc follows a script; the run stops on the plateau."""
    import lightning as L

    script = [0.1, 0.5, 0.700, 0.702, 0.705, 0.703, 0.704, 0.9, 0.9, 0.9]

    class Scripted(L.LightningModule):
        def __init__(self):
            super().__init__()
            self.w = torch.nn.Parameter(torch.zeros(1))

        def training_step(self, batch, i):
            return (self.w - 1.0).pow(2).sum()

        def validation_step(self, batch, i):
            self.log("val/acc", script[self.current_epoch])

        def configure_optimizers(self):
            return torch.optim.SGD(self.parameters(), lr=0.1)

    data = torch.utils.data.DataLoader(torch.zeros(2, 1), batch_size=1)
    cb = Plateau(patience=3, min_epochs=1, dirpath=str(tmp_path))
    trainer = L.Trainer(max_epochs=len(script), callbacks=[cb], logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0)
    trainer.fit(Scripted(), data, data)
    assert trainer.current_epoch == 7 and cb.converged              # stopped after epoch index 6 (trend over 5 level)
    assert json.loads((tmp_path / "convergence.json").read_text())["converged"] is True
    cb2 = Plateau(patience=3)
    trainer = L.Trainer(max_epochs=3, callbacks=[cb2], logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0)
    trainer.fit(Scripted(), data, data)
    assert trainer.current_epoch == 3 and not cb2.converged         # hit max_epochs before a plateau

    class Cosine(Scripted):                                         # level from epoch 2 on, a cosine over 10 epochs
        def validation_step(self, batch, i):
            self.log("val/acc", [0.1, 0.5] [self.current_epoch] if self.current_epoch < 2 else 0.7)

        def configure_optimizers(self):
            opt = torch.optim.SGD(self.parameters(), lr=0.1)
            sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=20)     # 2 steps per epoch, 10 epochs
            return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}

    cb3 = Plateau(patience=3, min_epochs=1, lr_fraction=0.25)
    trainer = L.Trainer(max_epochs=10, callbacks=[cb3], logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0)
    trainer.fit(Cosine(), data, data)
    # span and trend hold from epoch index 6 (values 0.7 x5); the learning rate reaches 1/4 of its start after index 6
    ratios = [h[2] for h in cb3.history]
    assert cb3.converged and cb3.stopped_epoch == 6 and ratios[-1] <= 0.25 < ratios[-2]
    assert ratios == pytest.approx([0.5 * (1 + math.cos(math.pi * (e + 1) / 10)) for e in range(7)], abs=1e-6)


def test_test_seed_fixes_the_test_scenes_whatever_the_seed():
    from datamodules.planar import PlanarGraspDataModule

    def ids(seed, test_seed):
        dm = PlanarGraspDataModule(image_size=64, n_train=3, n_val=2, n_test=3, num_workers=0, seed=seed, test_seed=test_seed)
        dm.setup()
        return {k: [dm.datasets[k].load(i)["id"] for i in range(len(dm.datasets[k]))] for k in ("train", "test")}, dm

    a, dm_a = ids(0, 7)
    b, dm_b = ids(1, 7)
    assert a["test"] == b["test"] == [f"synthetic-7-{i:06d}" for i in (5, 6, 7)] and a["train"] != b["train"]
    assert torch.equal(dm_a.datasets["test"][1]["image"], dm_b.datasets["test"][1]["image"])
    plain, _ = ids(3, None)                                          # null: the test scenes follow seed, as before
    same, dm_s = ids(3, 3)
    assert plain == same and plain["test"] == [f"synthetic-3-{i:06d}" for i in (5, 6, 7)]
    with pytest.raises(ConfigError, match="data.test_seed"):
        PlanarGraspDataModule(image_size=64, test_seed="a")


def test_test_items_refuses_a_module_without_rectangle_test_metrics(tmp_path):
    from zoo.callbacks import TestItems

    trainer = SimpleNamespace(world_size=1)
    with pytest.raises(ConfigError, match="test_best.*rectangle-accuracy"):
        TestItems(str(tmp_path / "t.csv")).on_test_start(trainer, torch.nn.Linear(1, 1))
    with pytest.raises(ConfigError, match="test_best.*one process"):
        TestItems(str(tmp_path / "t.csv")).on_test_start(SimpleNamespace(world_size=2), torch.nn.Linear(1, 1))


def test_rectangle_hits_are_what_update_counts():
    from zoo.metrics import RectangleAccuracy

    gts = torch.tensor([[[10.0, 10.0, 0.0, 20.0, 10.0]], [[30.0, 30.0, 0.0, 20.0, 10.0]], [[5.0, 5.0, 0.0, 8.0, 4.0]]])
    preds = torch.tensor([[10.0, 10.0, 0.1, 20.0, 10.0], [30.0, 30.0, 1.2, 20.0, 10.0], [float("nan")] * 5])
    m = RectangleAccuracy()
    assert m.hits(preds, gts).tolist() == [True, False, False]
    m.update(preds, gts)
    assert float(m.compute()) == pytest.approx(1 / 3)


TINY = ["trainer=debug", "trainer.max_epochs=2", "trainer.limit_val_batches=2", "trainer.limit_test_batches=2",
        "logger=csv", "data.n_train=4", "data.n_val=4", "data.n_test=6", "data.batch_size=4", "data.num_workers=0",
        "data.image_size=64", "data.test_seed=5"]


@pytest.mark.timeout(300)
def test_sweep_trials_test_their_best_checkpoint_on_the_same_images(tmp_path):
    """A repeat study with ``test: true``: named configurations switch the model group; each trial
    tests its best checkpoint (by the spec's metric on validation) and writes test_items.csv, whose
    column means are its test metrics; every trial's items are the same test images."""
    import optuna

    from zoo.cli import main
    from zoo.sweep import default_storage, load_spec, open_storage

    spec = {"base": ["callbacks=study", "callbacks.plateau.min_epochs=1", "callbacks.plateau.patience=2"],
            "metric": "val/loss", "direction": "minimize", "pruner": {"type": "none"}, "test": True, "trials": 4,
            "sampler": {"type": "repeat", "seeds": [0, 1],
                        "configs": [{"name": "small", "model": "ggcnn"}, {"name": "gr", "model": "grconvnet", "model.channels": 4}]},
            "claims": [{"a": "gr", "b": "small", "metric": "iou_0.30"}],
            "sizes": {"smoke": TINY}}
    path = tmp_path / "rep.yaml"
    path.write_text(yaml.safe_dump(spec))
    loaded = load_spec(path)
    assert loaded.claims == [{"name": "gr vs small", "a": "gr", "b": "small", "metric": "iou_0.30"}]
    assert loaded.overrides()[-3:] == ["test_best=true", "monitor.metric=val/loss", "monitor.mode=min"]
    assert main(["sweep", str(path)]) == 0
    trials = optuna.load_study(study_name="rep", storage=open_storage(default_storage(tmp_path, "rep"))).get_trials()
    assert len(trials) == 4 and all(t.state.name == "COMPLETE" for t in trials)
    ids = set()
    for t in trials:
        run = Path(t.user_attrs["run_dir"])
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        want = {0: "GGCNN", 1: "GRConvNet"}[t.params["config"]]
        assert cfg["model"]["_target_"].endswith(want) and "name" not in cfg.get("model", {})
        assert cfg["seed"] == t.params["seed"] and cfg["data"]["test_seed"] == 5
        with open(run / "test_items.csv") as f:
            rows = list(csv.DictReader(f))
        assert [r["item"] for r in rows] == [str(i) for i in range(6)]
        ids.add(tuple(r["id"] for r in rows))
        test = t.user_attrs["test"]
        for key in ("acc_iou25", "acc_iou45", "acc_iou25_ang15"):
            assert test[f"test/{key}"] == pytest.approx(sum(int(r[key]) for r in rows) / 6)
        summary = json.loads((run / "fit_summary.json").read_text())
        best = summary["best_checkpoint"]
        assert t.user_attrs["test_checkpoint"] == best and Path(best).parent == run / "checkpoints"
        # the best checkpoint is the epoch of the lowest val/loss (the spec's metric and direction)
        with open(run / "logs" / "metrics.csv") as f:
            val = [(int(r["epoch"]), float(r["val/loss"])) for r in csv.DictReader(f) if r.get("val/loss")]
        assert best.endswith(f"best-epoch{min(val, key=lambda e: e[1])[0]:03d}.ckpt")
        assert t.user_attrs["converged"] in (True, False) and (run / "convergence.json").is_file()
        assert t.user_attrs["test_set"] == {"source": "synthetic", "seed": 5, "n": 6, "image_size": 64}
    assert ids == {tuple(f"synthetic-5-{i:06d}" for i in range(8, 14))}


def test_spec_test_and_claims_are_checked(tmp_path):
    from zoo.sweep import load_spec

    base = {"metric": "val/acc", "sampler": {"type": "repeat", "seeds": [0], "configs": [{"name": "a"}, {"name": "b"}]}}

    def load(**fields):
        p = tmp_path / "s.yaml"
        p.write_text(yaml.safe_dump({**base, **fields}))
        return load_spec(p)

    with pytest.raises(ConfigError, match=r"spec.test"):
        load(test="yes")
    with pytest.raises(ConfigError, match=r"spec.claims\[0\].b"):
        load(claims=[{"a": "a", "b": "c"}])
    with pytest.raises(ConfigError, match=r"spec.claims\[0\].metric"):
        load(claims=[{"a": "a", "b": "b", "metric": "iou"}])
    with pytest.raises(ConfigError, match=r"spec.sampler.configs"):
        load(sampler={"type": "repeat", "seeds": [0], "configs": [{"name": "a"}, {"name": "a"}]})
    assert load().test is False and load().config_names() == ["a", "b"]


def test_shipped_seed_study_spec(root):
    from zoo.sweep import load_spec

    spec = load_spec(root / "sweeps" / "gaussian_ablation_seeds.yaml")
    assert spec.test and spec.n_target() == 27 and spec.sampler["seeds"] == [0, 1, 2]
    assert spec.config_names() == ["baseline", "glff", "ggt", "dcn", "glff_ggt", "full", "grconvnet", "ggcnn", "ggt_smoothl1"]
    assert "data.test_seed=0" in spec.base and "callbacks=study" in spec.base
    assert {(c["a"], c["b"]) for c in spec.claims} >= {("glff", "baseline"), ("glff", "ggt"), ("ggt", "baseline")}


@pytest.mark.parametrize("name", ["gaussian_ablation_seeds", "gaussian_sigma_seeds", "angle_bins_seeds"])
def test_every_configuration_of_the_planar_seed_studies_composes_at_the_cpu_size(root, name):
    """Each named configuration of a shipped seed study, at ``size=cpu``, composes to the model it
    names with the study protocol (configs/experiment/study_cpu.yaml) and the same test scenes."""
    from zoo.cli.fit import TRIAL
    from zoo.sweep import load_spec

    spec = load_spec(root / "sweeps" / f"{name}.yaml", size="cpu")
    assert spec.sampler["seeds"] == [0, 1, 2] and spec.test
    for config in spec.sampler["configs"]:
        overrides = [f"{k}={v}" for k, v in config.items() if k != "name"]
        cfg, _ = TRIAL.compose(spec.overrides() + overrides + ["seed=2"])
        assert cfg.data.test_seed == 0 and cfg.data.n_test >= 500 and cfg.data.image_size == 96
        assert cfg.model.optim.scheduler == "cosine" and cfg.callbacks.plateau.min_epochs == 20
        assert cfg.callbacks.precise_bn.batches == 100 and cfg.data.n_val == 500 and cfg.callbacks.ema.decay == 0.99
        assert list(cfg.callbacks).index("ema") < list(cfg.callbacks).index("precise_bn")   # swap in, then the statistics
        want = config.get("model", "gaussian_gcnn")
        assert cfg.model._target_.rsplit(".", 1)[1] == {"gaussian_gcnn": "GaussianGCNN", "grconvnet": "GRConvNet",
                                                         "ggcnn": "GGCNN"}[want]
        for key, value in config.items():
            if key.startswith("model."):
                assert OmegaConf.select(cfg, key) == value, (config["name"], key)


def _precise_fit(precise: int, epochs: int = 2):
    """A tiny Gaussian-GCNN fit; returns (model, per-validation running means of its first batch-norm layer,
    the per-batch input means that layer saw during the last precise pass)."""
    import lightning as L

    from datamodules.planar import PlanarGraspDataModule
    from zoo.callbacks import PreciseBN
    from zoo.planar import GaussianGCNN

    L.seed_everything(0, verbose=False)
    dm = PlanarGraspDataModule(image_size=32, n_train=24, n_val=4, n_test=2, batch_size=4, num_workers=0, seed=0)
    model = GaussianGCNN(channels=4, scales=1, dcn=False, glff=False)
    bn = next(m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d))
    seen, stats = [], []

    def hook(mod, inp, out):
        if mod.training and torch.is_grad_enabled() is False:      # the precise pass: BN in train mode, no grad
            seen.append(inp[0].detach().double().mean((0, 2, 3)))
    bn.register_forward_hook(hook)

    class Record(L.Callback):
        def on_validation_epoch_start(self, trainer, pl_module):
            stats.append((bn.running_mean.clone(), [s.clone() for s in seen]))
            seen.clear()

    callbacks = ([PreciseBN(batches=precise)] if precise else []) + [Record()]
    L.Trainer(max_epochs=epochs, logger=False, enable_checkpointing=False, enable_progress_bar=False,
              enable_model_summary=False, num_sanity_val_steps=0, accelerator="cpu", callbacks=callbacks,
              deterministic=True).fit(model, dm)
    return model, stats


def test_precise_bn_averages_the_statistics_of_the_first_training_batches_and_leaves_training_alone():
    model, stats = _precise_fit(precise=3)
    for running, batch_means in stats:
        assert len(batch_means) == 3                                      # 3 of the 6 training batches
        assert torch.allclose(running.double(), torch.stack(batch_means).mean(0), atol=1e-6)
    bn = next(m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d))
    assert bn.momentum == 0.1                                             # restored after each pass
    plain, plain_stats = _precise_fit(precise=0)
    # the weights are those of the same run without the callback: training uses batch statistics and
    # the random streams (the sampler's epoch seed) are left as they were
    for (k, a), b in zip(model.state_dict().items(), plain.state_dict().values()):
        if "running" not in k and "num_batches" not in k:
            assert torch.equal(a, b), k
    assert not torch.allclose(stats[-1][0], plain_stats[-1][0])          # only the statistics differ


def test_precise_bn_refuses_a_bad_batch_count():
    from zoo.callbacks import PreciseBN

    for bad in (-1, 2.5, True):
        with pytest.raises(ConfigError, match=r"callbacks\.precise_bn\.batches"):
            PreciseBN(batches=bad)


def test_ema_validates_saves_and_tests_the_averaged_weights(tmp_path):
    import lightning as L
    from lightning.pytorch.callbacks import ModelCheckpoint

    import zoo
    from datamodules.planar import PlanarGraspDataModule
    from zoo.callbacks import EMA, PreciseBN
    from zoo.planar import GaussianGCNN

    L.seed_everything(0, verbose=False)
    dm = PlanarGraspDataModule(image_size=32, n_train=16, n_val=4, n_test=4, batch_size=4, num_workers=0, seed=0)
    model = GaussianGCNN(channels=4, scales=1, dcn=False, glff=False)
    name = "net.stem.0.weight" if "net.stem.0.weight" in model.state_dict() else next(
        k for k, v in model.state_dict().items() if v.ndim == 4)
    seen = {}

    class Look(L.Callback):
        def on_validation_epoch_start(self, trainer, pl_module):
            seen.setdefault("val", []).append(pl_module.state_dict()[name].clone())

        def on_test_start(self, trainer, pl_module):
            seen["test"] = pl_module.state_dict()[name].clone()

    trainer = L.Trainer(max_epochs=2, logger=False, enable_progress_bar=False, enable_model_summary=False,
                        num_sanity_val_steps=0, accelerator="cpu", default_root_dir=tmp_path,
                        callbacks=[EMA(decay=0.5), PreciseBN(batches=2), Look(),
                                   ModelCheckpoint(dirpath=tmp_path, filename="last", monitor=None)])
    trainer.fit(model, dm)
    ckpt = torch.load(tmp_path / "last.ckpt", weights_only=False)
    averaged, current = ckpt["state_dict"][name], ckpt["current_model_state"][name]
    assert not torch.equal(averaged, current)                      # the averaged weights are what it holds
    assert torch.equal(seen["val"][-1], averaged)                  # and what the last validation ran
    trainer.test(model, datamodule=dm, ckpt_path=str(tmp_path / "last.ckpt"), verbose=False)
    assert torch.equal(seen["test"], averaged)                     # testing from it uses them too
    assert torch.equal(zoo.load(tmp_path / "last.ckpt").state_dict()[name], averaged)
