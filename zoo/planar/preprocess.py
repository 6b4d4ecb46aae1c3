"""Input preparation shared by every planar model.

Normalisation follows the GG-CNN / GR-ConvNet lineage: the depth channel has its per-image mean
subtracted and is clipped to ``[-1, 1]`` (metres); RGB channels (given in ``[0, 1]``) have their
per-image, per-channel mean subtracted. Missing depth (0, NaN or inf) is filled by OpenCV
inpainting before any of that (:func:`zoo.imaging.inpaint_depth`, re-exported here with
``INPUT_CHANNELS``; both live in the leaf :mod:`zoo.imaging` so that the data layer can use them
without loading the models).
"""
from __future__ import annotations

import torch

from zoo.imaging import INPUT_CHANNELS, inpaint_depth

__all__ = ["INPUT_CHANNELS", "inpaint_depth", "normalise_image"]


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
