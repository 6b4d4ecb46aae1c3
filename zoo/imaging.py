"""Image helpers shared by the data layer and the planar models; a leaf (numpy, OpenCV, torch only).

Depth images are float32 ``(H, W)`` arrays in metres, 0 / NaN / inf marking a missing pixel.
``INPUT_CHANNELS`` gives the channel count of each planar input layout: ``depth`` (1), ``rgb`` (3)
and ``rgbd`` (4, depth first).
"""
from __future__ import annotations

import cv2
import numpy as np

__all__ = ["INPUT_CHANNELS", "inpaint_depth"]

INPUT_CHANNELS = {"depth": 1, "rgb": 3, "rgbd": 4}


def inpaint_depth(depth: np.ndarray, missing_value: float = 0.0) -> np.ndarray:
    """Fill missing pixels (``missing_value``, NaN, inf) of a float depth image with OpenCV inpainting.

    Returns a new float32 array. An image with no valid pixel raises ``ValueError``.
    """
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim != 2:
        raise ValueError(f"depth image must be 2-D (H, W), got shape {d.shape}")
    missing = ~np.isfinite(d) | (d == missing_value)
    if not missing.any():
        return d.copy()
    if missing.all():
        raise ValueError("depth image has no valid pixel")
    filled = np.where(missing, 0.0, d).astype(np.float32)
    scale = float(np.abs(filled).max()) or 1.0
    pad = 1
    img = cv2.copyMakeBorder(filled / scale, pad, pad, pad, pad, cv2.BORDER_DEFAULT)
    mask = cv2.copyMakeBorder(missing.astype(np.uint8), pad, pad, pad, pad, cv2.BORDER_DEFAULT)
    out = cv2.inpaint(img, mask, 1, cv2.INPAINT_NS)[pad:-pad, pad:-pad] * scale
    return out.astype(np.float32)
