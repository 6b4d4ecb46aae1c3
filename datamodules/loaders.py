"""The train / val / test DataLoaders that GraspZoo's DataModules share."""
from __future__ import annotations

import torch
from torch.utils.data import DataLoader, Sampler

__all__ = ["SplitLoaders", "SeededSampler", "sample_rng_seed"]


class SeededSampler(Sampler):
    """Shuffled training order plus a per-epoch augmentation seed, both drawn in the main process.

    Each pass draws one 63-bit seed from the global torch RNG and yields ``(index, seed)`` in a
    random order (a permutation from a generator seeded by the same draw). A dataset that builds
    its augmentation RNG from that pair (:func:`sample_rng_seed`) gives every sample the same
    augmentation whatever the number of DataLoader workers and whether they persist: the only state
    is the main process's torch RNG, which :class:`zoo.callbacks.RNGState` saves in every checkpoint.
    So a run resumed from ``last.ckpt`` continues exactly as the uninterrupted run, and
    ``data.num_workers=0`` and ``=1`` train identically.
    """

    def __init__(self, n: int):
        self.n = int(n)

    def __len__(self) -> int:
        return self.n

    def __iter__(self):
        seed = int(torch.empty((), dtype=torch.int64).random_().item())
        order = torch.randperm(self.n, generator=torch.Generator().manual_seed(seed)).tolist()
        return iter([(i, seed) for i in order])


def sample_rng_seed(key) -> tuple[int, list[int] | None]:
    """``(index, numpy seed)`` of a dataset key: ``(index, epoch_seed)`` from :class:`SeededSampler`,
    or a bare index (direct indexing), whose seed is then drawn from the global torch RNG."""
    if isinstance(key, (tuple, list)):
        index, seed = key
        return int(index), [int(seed) & 0x7FFF_FFFF_FFFF_FFFF, int(index)]
    return int(key), [int(torch.randint(0, 2**31 - 1, (1,)).item())]


class SplitLoaders:
    """Mixin for a ``LightningDataModule`` with ``datasets`` (``train`` / ``val`` / ``test``),
    ``batch_size``, ``num_workers``, ``pin_memory`` and an idempotent ``setup()``; a subclass sets
    ``collate = staticmethod(its_collate_fn)``. Training batches are shuffled by a
    :class:`SeededSampler` (the training dataset must accept its ``(index, seed)`` keys); the
    others are in order."""

    collate = None

    def _loader(self, part: str, shuffle: bool) -> DataLoader:
        self.setup()
        data = self.datasets[part]
        # The loader's own generator: its workers' base seed is not drawn from the global torch RNG,
        # which therefore advances the same way with or without (persistent) workers (see SeededSampler).
        return DataLoader(data, batch_size=self.batch_size, sampler=SeededSampler(len(data)) if shuffle else None,
                          num_workers=self.num_workers, persistent_workers=self.num_workers > 0,
                          collate_fn=self.collate, pin_memory=self.pin_memory,
                          generator=torch.Generator().manual_seed(0))

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", False)
