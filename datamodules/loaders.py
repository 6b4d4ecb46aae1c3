"""The train / val / test DataLoaders that GraspZoo's DataModules share."""
from __future__ import annotations

from torch.utils.data import DataLoader

__all__ = ["SplitLoaders"]


class SplitLoaders:
    """Mixin for a ``LightningDataModule`` with ``datasets`` (``train`` / ``val`` / ``test``),
    ``batch_size``, ``num_workers``, ``pin_memory`` and an idempotent ``setup()``; a subclass sets
    ``collate = staticmethod(its_collate_fn)``. Training batches are shuffled, the others not."""

    collate = None

    def _loader(self, part: str, shuffle: bool) -> DataLoader:
        self.setup()
        return DataLoader(self.datasets[part], batch_size=self.batch_size, shuffle=shuffle, num_workers=self.num_workers,
                          persistent_workers=self.num_workers > 0, collate_fn=self.collate, pin_memory=self.pin_memory)

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", True)

    def val_dataloader(self) -> DataLoader:
        return self._loader("val", False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", False)
