"""Input preparation shared by every planar model and reader.

Normalisation follows the GG-CNN / GR-ConvNet lineage: the depth channel has its per-image mean
subtracted and is clipped to ``[-1, 1]`` (metres); RGB channels (given in ``[0, 1]``) have their
per-image, per-channel mean subtracted. Missing depth (0, NaN or inf) is filled by OpenCV
inpainting before any of that.
"""
from __future__ import annotations

import cv2
import numpy as np
import torch

__all__ = ["INPUT_CHANNELS", "inpaint_depth", "normalise_image"]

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


def normalise_image(image: torch.Tensor, input_mode: str = "depth") -> torch.Tensor:
    """Normalise a ``(B, C, H, W)`` batch in the layout of ``input_mode`` (depth | rgb | rgbd).

    For ``rgbd`` channel 0 is depth and channels 1-3 are RGB.
    """
    if input_mode not in INPUT_CHANNELS:
        raise ValueError(f"input mode must be one of {sorted(INPUT_CHANNELS)}, got {input_mode!r}")
    expected = INPUT_CHANNELS[input_mode]
    if image.ndim != 4 or image.shape[1] != expected:
        raise ValueError(
            f"input {input_mode!r} expects images of shape (B, {expected}, H, W), got {tuple(image.shape)}"
        )
    centred = image - image.mean(dim=(2, 3), keepdim=True)
    if input_mode == "rgb":
        return centred
    depth = centred[:, :1].clamp(-1.0, 1.0)
    return torch.cat([depth, centred[:, 1:]], 1) if input_mode == "rgbd" else depth
