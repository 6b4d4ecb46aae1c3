"""A start that fails before training (``trainer=gpu`` without a GPU, a logger whose library is missing)
leaves no run folder behind: the folder it created, holding only its start files, is removed (a
folder that was there, empty, is emptied again); one holding anything else is left as it is."""
from pathlib import Path

import pytest
import torch

from test_run_errors import TINY, one_error_line, zoo
from zoo.runs import RUN_LOCK, discard_failed_start, lock_run, missing_folder


@pytest.mark.skipif(torch.cuda.is_available(), reason="trainer=gpu starts on this machine")
def test_fit_on_a_missing_gpu_removes_the_run_folder_it_created(tmp_path):
    run = tmp_path / "runs" / "ggcnn" / "first"
    res = zoo("fit", *TINY, "trainer=gpu", f"run_dir={run}")
    one_error_line(res, "fit", "trainer")
    assert not (tmp_path / "runs").exists(), sorted(p.name for p in tmp_path.rglob("*"))
    mine = tmp_path / "mine"                    # a folder the user made: kept (empty, so the fixed command runs)
    mine.mkdir()
    res = zoo("fit", *TINY, "trainer=gpu", f"run_dir={mine}")
    one_error_line(res, "fit", "trainer")
    assert mine.is_dir() and sorted(p.name for p in mine.iterdir() if p.name != RUN_LOCK) == []


def _started(run: Path) -> None:
    run.mkdir(parents=True)
    (run / "config.yaml").write_text("seed: 0\n")
    (run / "provenance.json").write_text("{}\n")


def test_discard_failed_start_removes_only_start_files_of_a_folder_it_created(tmp_path):
    run = tmp_path / "a" / "b" / "run"
    created = missing_folder(run)
    assert created == tmp_path / "a"
    _started(run)
    (run / "logs").mkdir()                      # an empty folder a logger made: no result
    lock = lock_run(run)
    assert discard_failed_start(run, created, lock) and lock.fd is None
    assert not (tmp_path / "a").exists()

    kept = tmp_path / "kept"                    # a checkpoint was written: the folder stays, whole
    _started(kept)
    (kept / "checkpoints").mkdir()
    (kept / "checkpoints" / "last.ckpt").write_bytes(b"x")
    assert not discard_failed_start(kept, kept)
    assert sorted(p.name for p in kept.rglob("*")) == ["checkpoints", "config.yaml", "last.ckpt", "provenance.json"]

    theirs = tmp_path / "theirs"                # there before this start: the folder stays, emptied of the start files
    _started(theirs)
    assert discard_failed_start(theirs, None)
    assert theirs.is_dir() and list(theirs.iterdir()) == []
    outside = tmp_path / "x" / "run"            # `created` must be the folder or one of its parents
    _started(outside)
    assert not discard_failed_start(outside, tmp_path / "y")
    assert (outside / "config.yaml").is_file()
