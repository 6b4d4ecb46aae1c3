"""Lightning DDP on 2 CPU processes (gloo): a fit runs, and evaluation metrics are synced across ranks."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DATA = ["data.n_train=16", "data.n_val=8", "data.n_test=16", "data.image_size=96", "data.batch_size=4", "data.num_workers=0"]
DDP = ["trainer=ddp", "trainer.accelerator=cpu", "trainer.devices=2"]


def _zoo(*args):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1"}
    res = subprocess.run([sys.executable, "-m", "zoo", *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=400)
    assert res.returncode == 0, res.stderr[-3000:]
    return res


@pytest.mark.timeout(900)
def test_ddp_fit_on_two_cpu_processes_and_synced_test_metrics(tmp_path):
    _zoo("fit", "model=ggcnn", *DATA, *DDP, "trainer.max_epochs=1", "callbacks=minimal", "logger=none", f"run_dir={tmp_path / 'fit'}")
    ckpt = tmp_path / "fit" / "checkpoints" / "last.ckpt"
    assert ckpt.is_file()
    _zoo("test", f"ckpt={ckpt}", *DATA, "callbacks=minimal", "logger=none", f"run_dir={tmp_path / 'one'}")
    _zoo("test", f"ckpt={ckpt}", *DATA, *DDP, "callbacks=minimal", "logger=none", f"run_dir={tmp_path / 'two'}")
    one = json.loads((tmp_path / "one" / "test_metrics.json").read_text())["test"]
    two = json.loads((tmp_path / "two" / "test_metrics.json").read_text())["test"]
    acc = [k for k in one if k.startswith("test/acc")]
    assert len(acc) >= 10
    # each rank saw 8 of the 16 test images; the synced rectangle accuracy is that of all 16
    assert {k: one[k] for k in acc} == {k: two[k] for k in acc}
    assert all(abs(one[k] * 16 - round(one[k] * 16)) < 1e-6 for k in acc)


def _rank(rank: int, world: int, init: str, out: str) -> None:
    import torch
    import torch.distributed as dist

    from zoo.metrics import RectangleAccuracy

    dist.init_process_group("gloo", init_method=init, rank=rank, world_size=world)
    gt = torch.tensor([[[50.0, 50.0, 0.0, 40.0, 20.0]]]).repeat(3, 1, 1)
    pred = gt[:, 0].clone()
    if rank == 1:
        pred[:2, 0] += 100.0                       # rank 1: two of its three images wrong
    metric = RectangleAccuracy()
    metric.update(pred, gt)
    value = float(metric.compute())                # synced over both ranks
    Path(out, f"rank{rank}.txt").write_text(f"{value} {int(metric.correct)} {int(metric.total)}")
    dist.destroy_process_group()


def test_rectangle_accuracy_states_sum_across_ranks(tmp_path):
    import torch.multiprocessing as mp

    init = f"file://{tmp_path / 'rendezvous'}"
    mp.spawn(_rank, args=(2, init, str(tmp_path)), nprocs=2, join=True)
    local = {0: (3, 3), 1: (1, 3)}                # each rank keeps its own counts ...
    for r in (0, 1):
        value, correct, total = (tmp_path / f"rank{r}.txt").read_text().split()
        assert (int(correct), int(total)) == local[r]
        assert float(value) == pytest.approx(4 / 6)   # ... and computes over both: not 1.0 or 1/3
