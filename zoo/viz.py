"""Pictures: grasp overlays on depth or RGB images."""
from __future__ import annotations

import cv2
import numpy as np

from zoo.geometry import rect_to_corners

__all__ = ["depth_to_bgr", "draw_grasps"]


def depth_to_bgr(depth: np.ndarray) -> np.ndarray:
    """Depth (H, W) -> colour-mapped BGR uint8 (near = bright), robust to holes and outliers."""
    d = np.asarray(depth, dtype=np.float32)
    valid = np.isfinite(d) & (d > 0)
    if not valid.any():
        return np.zeros(d.shape + (3,), np.uint8)
    lo, hi = np.percentile(d[valid], [1, 99])
    norm = np.clip((hi - np.where(valid, d, hi)) / max(hi - lo, 1e-6), 0, 1)
    return cv2.applyColorMap((norm * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)


def draw_grasps(image: np.ndarray, grasps: np.ndarray, thickness: int = 2) -> np.ndarray:
    """Draw ``(k, 5+)`` rectangles on a BGR image (or a depth image, colour-mapped first).

    The two edges along the grasp axis are drawn in red (the fingers sweep them), the jaw edges
    in green; the best grasp (row 0) is labelled with its rank and quality when present.
    """
    img = depth_to_bgr(image) if image.ndim == 2 else np.ascontiguousarray(image[..., :3]).copy()
    if img.dtype != np.uint8:
        img = (np.clip(img, 0, 1) * 255).astype(np.uint8)
    g = np.asarray(grasps, dtype=np.float64).reshape(-1, np.asarray(grasps).shape[-1] if np.asarray(grasps).size else 5)
    for rank, row in enumerate(g):
        if not np.isfinite(row[:5]).all():
            continue
        c = np.round(rect_to_corners(row[:5])).astype(np.int32)
        for a, b, colour in ((0, 1, (0, 0, 255)), (3, 2, (0, 0, 255)), (1, 2, (0, 255, 0)), (3, 0, (0, 255, 0))):
            cv2.line(img, tuple(int(v) for v in c[a]), tuple(int(v) for v in c[b]), colour, thickness, cv2.LINE_AA)
        centre = (int(round(row[0])), int(round(row[1])))
        cv2.circle(img, centre, 2, (255, 255, 255), -1)
        label = f"{rank + 1}" + (f" {row[5]:.2f}" if len(row) > 5 else "")
        cv2.putText(img, label, (centre[0] + 4, centre[1] - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return img
