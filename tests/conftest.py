import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("WANDB_MODE", "disabled")
if os.environ.get("PYTEST_XDIST_WORKER"):
    # `make test` runs two workers on two cores: one thread each (and in the CLIs they start), not two apiece
    for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")


@pytest.fixture(scope="session")
def root() -> Path:
    return ROOT


def _run_zoo(*args, cwd=None, timeout=300):
    """Run `python -m zoo ARGS` in a fresh process; returns the CompletedProcess."""
    import subprocess

    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-m", "zoo", *map(str, args)], cwd=cwd or ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.fixture
def run_zoo():
    """`run_zoo("fit", "model=ggcnn", ...)` runs the CLI in a fresh process."""
    return _run_zoo


def _train_steps(model, batch, steps: int, lr: float) -> list[float]:
    """Adam steps of ``model.compute_loss`` on one batch; the loss before each step."""
    import torch

    opt = torch.optim.Adam(model.parameters(), lr=lr)
    losses = []
    for _ in range(steps):
        loss = model.compute_loss(model(batch["image"]), batch["grasps"])["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return losses


@pytest.fixture
def train_steps():
    """`train_steps(model, batch, steps, lr)` -> losses of fitting one batch."""
    return _train_steps


@pytest.fixture
def quiet_trainer(tmp_path):
    """`quiet_trainer(max_steps)`: a Lightning Trainer with one val/test batch and no logging or checkpoints."""
    import lightning as L

    def make(max_steps: int):
        return L.Trainer(max_steps=max_steps, limit_val_batches=1, limit_test_batches=1, logger=False,
                         enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                         num_sanity_val_steps=0, default_root_dir=tmp_path)

    return make


@pytest.fixture
def one_thread():
    """One torch intra-op thread for the test (restored after): on a shared 2-core machine,
    two-thread parallel regions stall small point-cloud ops."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="session")
def grasping_ggcnn(tmp_path_factory):
    """``(checkpoint path, model)``: a randomly initialised GG-CNN that puts grasps on every image
    (quality threshold 0, quality bias 1), saved as a zoo checkpoint; for CLI tests of predict/export."""
    import lightning as L
    import torch

    from zoo.planar import GGCNN

    torch.manual_seed(0)
    model = GGCNN(quality_threshold=0.0)
    with torch.no_grad():
        model.net.heads["quality"].bias.fill_(1.0)     # random weights: every image has grasps
    trainer = L.Trainer(max_steps=0, logger=False, enable_checkpointing=False, enable_progress_bar=False)
    trainer.strategy.connect(model)
    path = tmp_path_factory.mktemp("ckpt") / "m.ckpt"
    trainer.save_checkpoint(path)
    return path, model.eval()


def load_study_script(rel: str, name: str):
    """A script under studies/ (not a package) loaded as module ``name``."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, ROOT / rel)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
