"""Probes of generated scenes shared by the synthetic-data tests."""
import math

import numpy as np


def lookup(img: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Values of ``img`` at the (rounded, clipped) pixels ``xy`` (..., 2) as (x, y)."""
    ij = np.rint(xy).astype(int)
    return img[np.clip(ij[..., 1], 0, img.shape[0] - 1), np.clip(ij[..., 0], 0, img.shape[1] - 1)]


def raised_along_opening(height: np.ndarray, cx: float, cy: float, a: float, w: float, step: float = 0.25) -> np.ndarray:
    """Samples every ``step`` px along a grasp's opening: True where the scene stands above 30% of the centre's height."""
    t = np.arange(-w / 2, w / 2 + 1e-9, step)
    hs = lookup(height, np.stack([cx + t * math.cos(a), cy - t * math.sin(a)], -1))
    return hs > 0.3 * lookup(height, np.array([cx, cy]))
