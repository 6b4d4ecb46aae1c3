"""Every file that is not a usable checkpoint is named with the reason (zoo.registry.read_checkpoint / load),
never a traceback and never the advice to load it unsafely."""
import os

import lightning as L
import pytest
import torch

import zoo
from zoo.errors import CheckpointError, CheckpointNotFound


class Foreign:      # stands in for a class of another project pickled into a checkpoint
    pass


def _bad_files(tmp_path):
    (tmp_path / "empty.ckpt").write_bytes(b"")
    (tmp_path / "random.ckpt").write_bytes(os.urandom(4096))
    torch.save({"a": 1}, tmp_path / "dict.ckpt")
    torch.save({"w": torch.zeros(10_000)}, tmp_path / "full.ckpt")
    full = (tmp_path / "full.ckpt").read_bytes()
    (tmp_path / "truncated.ckpt").write_bytes(full[: len(full) // 2])
    torch.save({"m": Foreign()}, tmp_path / "pickle.ckpt")
    torch.save({"zoo_model": "nonesuch", "state_dict": {}}, tmp_path / "unknown.ckpt")
    return {
        "empty": "empty", "random": "not a PyTorch checkpoint", "dict": "not a GraspZoo checkpoint",
        "truncated": "truncated", "pickle": "Foreign", "unknown": "nonesuch",
    }


def test_each_bad_file_gets_its_reason_and_no_unsafe_advice(tmp_path):
    for name, reason in _bad_files(tmp_path).items():
        with pytest.raises(CheckpointError) as exc:
            zoo.load(tmp_path / f"{name}.ckpt")
        msg = str(exc.value)
        assert f"{name}.ckpt" in msg and reason in msg, msg
        assert "weights_only=False" not in msg and "\n" not in msg
    with pytest.raises(CheckpointNotFound):
        zoo.load(tmp_path / "missing.ckpt")
    with pytest.raises(FileNotFoundError):          # still a FileNotFoundError for callers that catch that
        zoo.load(tmp_path / "missing.ckpt")
    with pytest.raises(CheckpointError, match="is a directory"):
        zoo.load(tmp_path)


def test_a_checkpoint_of_another_thread_says_what_it_is_and_where_it_goes(tmp_path):
    from test_tog_models import TINY_V2, RandomTOG

    from zoo.registry import checkpoint_thread
    from zoo.tog.v2 import TOGv2

    model = TOGv2(**TINY_V2)
    trainer = L.Trainer(max_steps=1, limit_val_batches=1, logger=False, enable_checkpointing=False,
                        enable_progress_bar=False, enable_model_summary=False, num_sanity_val_steps=0,
                        default_root_dir=tmp_path)
    trainer.fit(model, datamodule=RandomTOG(n_batches=1))
    path = tmp_path / "tog.ckpt"
    trainer.save_checkpoint(path)
    assert checkpoint_thread(path) == "tog"
    assert zoo.load(path, thread="tog").thread == "tog"
    with pytest.raises(CheckpointError) as exc:
        zoo.load(path, thread="planar", verb="predict")
    msg = str(exc.value)
    assert "tog_v2" in msg and "zoo predict needs a planar model" in msg and "zoo plan" in msg
