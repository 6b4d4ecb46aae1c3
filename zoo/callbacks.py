"""Lightning callbacks shared by every GraspZoo run."""
from __future__ import annotations

import random

import lightning as L
import numpy as np
import torch

__all__ = ["RNGState"]


class RNGState(L.Callback):
    """Save the random number generators in every checkpoint and restore them on resume.

    Lightning checkpoints hold the weights, optimiser and loop counters but not the global RNG
    states, so a run resumed from ``last.ckpt`` would shuffle and augment the rest of its epochs
    differently from an uninterrupted run. With this callback (in every ``callbacks`` config) a run
    killed mid-epoch and resumed with ``ckpt_path=.../last.ckpt`` finishes with the same metrics
    as the uninterrupted run of the same seed (CPU, ``trainer.deterministic=true``): the states
    are taken when the checkpoint is written, at the end of an epoch, and the resumed run starts
    the next epoch from them. The states are plain lists and tensors, so checkpoints still load
    with torch's default ``weights_only``.
    """

    def state_dict(self) -> dict:
        name, keys, pos, has_gauss, cached = np.random.get_state()
        version, internal, gauss = random.getstate()
        state = {
            "torch": torch.get_rng_state(),
            "numpy": [name, keys.tolist(), int(pos), int(has_gauss), float(cached)],
            "python": [list(internal), version, gauss],
        }
        if torch.cuda.is_available() and torch.cuda.is_initialized():
            state["cuda"] = torch.cuda.get_rng_state_all()
        return state

    def load_state_dict(self, state: dict) -> None:
        if not state:
            return
        torch.set_rng_state(state["torch"])
        name, keys, pos, has_gauss, cached = state["numpy"]
        np.random.set_state((name, np.asarray(keys, dtype=np.uint32), pos, has_gauss, cached))
        internal, version, gauss = state["python"]
        random.setstate((version, tuple(internal), gauss))
        if "cuda" in state and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(state["cuda"])
