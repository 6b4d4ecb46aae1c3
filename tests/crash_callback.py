"""A callback that kills its own process at a given training step of a new run, not of a resumed one
(crash tests only: a resume restores the run's config, this callback included)."""
import os
import signal

import lightning as L


class KillAtStep(L.Callback):
    def __init__(self, step: int):
        self.step = int(step)
        self.fresh = True

    def on_train_start(self, trainer, pl_module):
        self.fresh = trainer.global_step == 0          # a resumed run starts at its checkpoint's step

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
        if self.fresh and trainer.global_step == self.step:
            os.kill(os.getpid(), signal.SIGKILL)


class SlowSteps(L.Callback):
    """Sleep after every training step, so that a test can signal a run while it trains."""

    def __init__(self, seconds: float):
        self.seconds = float(seconds)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
        import time

        time.sleep(self.seconds)
