"""Pictures: grasp overlays on depth or RGB images; affordance fields and view plans."""
from __future__ import annotations

import cv2
import numpy as np

from zoo.geometry import rect_to_corners

__all__ = ["depth_to_bgr", "draw_grasps", "draw_view_plan", "LabelPlacer"]

#: a label's box in pixels: ``(x0, y0, x1, y1)``, ``x1`` / ``y1`` exclusive
Box = tuple[int, int, int, int]


def boxes_overlap(a: Box, b: Box) -> bool:
    """Whether two boxes share a pixel."""
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


class LabelPlacer:
    """Text labels near their anchors, no two overlapping, each wholly inside the image.

    :meth:`draw` tries candidate boxes around the anchor, nearest first (above right of it, then
    the other seven sides, then rings further out) and takes the first that is inside the image
    and clear of every label already placed and of every :meth:`block`-ed box; when no ring has a
    free slot it takes the free slot of a grid over the whole image nearest to the anchor and
    joins the two by a thin line. A label with no free slot anywhere is not drawn
    (:attr:`dropped` counts them), so that labels never cover one another.
    """

    RINGS = 6

    def __init__(self, shape: tuple[int, ...], scale: float = 0.4, thickness: int = 1, pad: int = 1,
                 font: int = cv2.FONT_HERSHEY_SIMPLEX):
        self.h, self.w = int(shape[0]), int(shape[1])
        self.scale, self.thickness, self.pad, self.font = scale, thickness, pad, font
        self.boxes: list[Box] = []          # the labels placed, in order
        self.blocked: list[Box] = []        # what labels must not cover (grasp centres, a title)
        self.dropped = 0

    def block(self, box: Box) -> None:
        self.blocked.append(tuple(int(v) for v in box))

    def size(self, text: str) -> tuple[int, int, int]:
        """``(width, height, baseline)`` of ``text``'s box, padding included."""
        (tw, th), base = cv2.getTextSize(text, self.font, self.scale, self.thickness)
        return tw + 2 * self.pad, th + base + 2 * self.pad, base

    def _free(self, box: Box) -> bool:
        if box[0] < 0 or box[1] < 0 or box[2] > self.w or box[3] > self.h:
            return False
        return not any(boxes_overlap(box, other) for other in self.boxes + self.blocked)

    def _candidates(self, ax: int, ay: int, bw: int, bh: int):
        for ring in range(self.RINGS):
            d = 4 + ring * (bh + 1)
            for x0, y0 in ((ax + d, ay - d - bh), (ax + d, ay + d), (ax - d - bw, ay - d - bh), (ax - d - bw, ay + d),
                           (ax + d, ay - bh // 2), (ax - d - bw, ay - bh // 2), (ax - bw // 2, ay - d - bh),
                           (ax - bw // 2, ay + d)):
                yield (x0, y0, x0 + bw, y0 + bh), ring

    def _grid(self, ax: int, ay: int, bw: int, bh: int):
        xs, ys = np.arange(0, self.w - bw + 1, max(1, bw // 4)), np.arange(0, self.h - bh + 1, max(1, bh // 2))
        if not len(xs) or not len(ys):
            return
        gx, gy = (a.ravel() for a in np.meshgrid(xs, ys))
        x0, y0 = gx.astype(np.int64), gy.astype(np.int64)
        taken = np.asarray(self.boxes + self.blocked, np.int64).reshape(-1, 4)
        free = np.ones(len(x0), bool)
        for t in taken:
            free &= ~((x0 < t[2]) & (t[0] < x0 + bw) & (y0 < t[3]) & (t[1] < y0 + bh))
        if not free.any():
            return
        x0, y0 = x0[free], y0[free]
        k = int(np.argmin((x0 + bw / 2 - ax) ** 2 + (y0 + bh / 2 - ay) ** 2))
        yield (int(x0[k]), int(y0[k]), int(x0[k]) + bw, int(y0[k]) + bh)

    def place(self, text: str, anchor) -> tuple[Box, bool] | None:
        """The box for ``text`` near ``anchor`` ``(x, y)`` and whether it is away from it (a leader
        line is due), or None when no free slot is left; the box is then taken."""
        ax, ay = int(round(anchor[0])), int(round(anchor[1]))
        bw, bh, _ = self.size(text)
        for box, ring in self._candidates(ax, ay, bw, bh):
            if self._free(box):
                self.boxes.append(box)
                return box, ring > 0
        for box in self._grid(ax, ay, bw, bh):
            self.boxes.append(box)
            return box, True
        self.dropped += 1
        return None

    def draw(self, img: np.ndarray, text: str, anchor, colour=(255, 255, 255), background=(0, 0, 0)) -> Box | None:
        """Place ``text`` (see :meth:`place`) and write it on ``img`` on a filled ``background`` box
        (None: none); returns its box, or None when it was not drawn."""
        return self.draw_all(img, [(text, anchor, colour)], background)[0]

    def draw_all(self, img: np.ndarray, labels, background=(0, 0, 0)) -> list[Box | None]:
        """Place ``labels`` ``[(text, anchor, colour), ...]`` in order (the first gets the nearest
        slot), then draw every leader line before any label, so that no line crosses a label."""
        placed = [(text, anchor, colour, self.place(text, anchor)) for text, anchor, colour in labels]
        for _, anchor, colour, where in placed:
            if where is not None and where[1]:
                (x0, y0, x1, y1), ax, ay = where[0], int(round(anchor[0])), int(round(anchor[1]))
                cv2.line(img, (ax, ay), (min(max(ax, x0), x1 - 1), min(max(ay, y0), y1 - 1)), colour, 1, cv2.LINE_AA)
        for text, _, colour, where in placed:
            if where is None:
                continue
            x0, y0, x1, y1 = where[0]
            if background is not None:
                cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), background, -1)
            _, _, base = self.size(text)
            cv2.putText(img, text, (x0 + self.pad, y1 - self.pad - base), self.font, self.scale, colour, self.thickness,
                        cv2.LINE_AA)
        return [None if where is None else where[0] for *_, where in placed]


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
    in green, the centre as a white dot; every grasp is labelled with its rank (and quality when
    present) in white on black, after all grasps are drawn. Labels never overlap one another or
    cover a grasp's centre: each takes the nearest free slot around its centre, best rank first
    (:class:`LabelPlacer`, a thin line joins a label placed further out).
    """
    img = depth_to_bgr(image) if image.ndim == 2 else np.ascontiguousarray(image[..., :3]).copy()
    if img.dtype != np.uint8:
        img = (np.clip(img, 0, 1) * 255).astype(np.uint8)
    g = np.asarray(grasps, dtype=np.float64).reshape(-1, np.asarray(grasps).shape[-1] if np.asarray(grasps).size else 5)
    labels = []
    for rank, row in enumerate(g):
        if not np.isfinite(row[:5]).all():
            continue
        c = np.round(rect_to_corners(row[:5])).astype(np.int32)
        for a, b, colour in ((0, 1, (0, 0, 255)), (3, 2, (0, 0, 255)), (1, 2, (0, 255, 0)), (3, 0, (0, 255, 0))):
            cv2.line(img, tuple(int(v) for v in c[a]), tuple(int(v) for v in c[b]), colour, thickness, cv2.LINE_AA)
        centre = (int(round(row[0])), int(round(row[1])))
        cv2.circle(img, centre, 2, (255, 255, 255), -1)
        quality = f" {row[5]:.2f}" if len(row) > 5 and np.isfinite(row[5]) else ""
        labels.append((f"{rank + 1}{quality}", centre))
    placer = LabelPlacer(img.shape)
    for _, (x, y) in labels:
        placer.block((x - 2, y - 2, x + 3, y + 3))
    placer.draw_all(img, [(text, centre, (255, 255, 255)) for text, centre in labels])
    return img


def _colour_bar(height: int, lo: float, hi: float, label: str, width: int = 78) -> np.ndarray:
    """A vertical JET colour bar (``hi`` red at the top, ``lo`` blue at the bottom) with both values
    written beside it and ``label`` above, as a BGR panel ``(height, width, 3)``."""
    panel = np.full((height, width, 3), 255, np.uint8)
    top, bottom = 26, height - 26
    ramp = np.linspace(255, 0, bottom - top).astype(np.uint8).reshape(-1, 1)
    panel[top:bottom, 8:22] = cv2.applyColorMap(ramp, cv2.COLORMAP_JET)[:, :1]
    font = cv2.FONT_HERSHEY_SIMPLEX
    cv2.putText(panel, label, (4, 14), font, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
    for value, y in ((hi, top + 5), (lo, bottom)):
        cv2.putText(panel, f"{value:.3g}", (26, y), font, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
    return panel


def draw_view_plan(points: np.ndarray, affordance: np.ndarray, target=None, target_points: np.ndarray | None = None,
                   cameras: np.ndarray | None = None, chosen=None, obstacles: np.ndarray | None = None,
                   camera_losses: np.ndarray | None = None, size: int = 320, title: str = "") -> np.ndarray:
    """An affordance field and a view plan as a BGR image of three orthographic panels: the top
    view (x right, y up) of everything with the candidate cameras, then close-ups of the object
    from the top (x, y) and the side (x, z).

    Points are coloured by ``affordance`` on its own range (JET: blue at the lowest value -> red at
    the highest; a trained model's field often spans a few hundredths) and a colour bar at the right
    states that range; ``obstacles`` grey, the
    ``target_points`` (the chosen cluster) ringed in white, the ``target`` a magenta cross;
    candidate ``cameras (C, 3)`` are small dots (shaded by ``camera_losses``, darker = lower
    loss, when given) and the ``chosen`` camera position a green disc with its line of sight
    (in the close-ups the line leaves the panel towards the camera).
    """
    pts = np.asarray(points, np.float64).reshape(-1, 3)
    aff = np.asarray(affordance, np.float64).reshape(-1)
    finite = aff[np.isfinite(aff)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    aff = np.clip((np.nan_to_num(aff, nan=lo) - lo) / max(hi - lo, 1e-12), 0, 1)
    obs = None if obstacles is None or not len(obstacles) else np.asarray(obstacles, np.float64).reshape(-1, 3)
    cams = None if cameras is None or not len(cameras) else np.asarray(cameras, np.float64).reshape(-1, 3)
    ch = None if chosen is None else np.asarray(chosen, np.float64).reshape(1, 3)
    tgt = None if target is None else np.asarray(target, np.float64).reshape(1, 3)
    colours = cv2.applyColorMap((aff * 255).astype(np.uint8).reshape(-1, 1), cv2.COLORMAP_JET).reshape(-1, 3)
    margin = 12

    def panel(axes: tuple[int, int], extent: np.ndarray, label: str, with_cameras: bool) -> np.ndarray:
        lo, hi = extent.min(0), extent.max(0)
        span = float((hi - lo)[list(axes)].max()) * 1.15 + 1e-6
        mid = (lo + hi) / 2

        def px(p: np.ndarray) -> np.ndarray:
            uv = (p[:, axes] - mid[list(axes)]) / span
            return np.stack([(uv[:, 0] + 0.5) * (size - 2 * margin) + margin, (0.5 - uv[:, 1]) * (size - 2 * margin) + margin],
                            -1).round().clip(-10_000, 10_000).astype(np.int32)

        img = np.full((size, size, 3), 255, np.uint8)
        if obs is not None:
            for u, v in px(obs):
                cv2.circle(img, (int(u), int(v)), 1, (170, 170, 170), -1)
        if with_cameras and cams is not None:
            shade = np.full(len(cams), 0.5) if camera_losses is None else np.asarray(camera_losses, np.float64)
            if camera_losses is not None and np.ptp(shade) > 0:
                shade = (shade - shade.min()) / np.ptp(shade)
            for (u, v), s_ in zip(px(cams), shade):
                g = int(40 + 180 * s_)
                cv2.circle(img, (int(u), int(v)), 2, (g, g, g), -1)
        order = np.argsort(aff)
        r = 2 if with_cameras else 3
        for (u, v), c in zip(px(pts[order]), colours[order]):
            cv2.circle(img, (int(u), int(v)), r, tuple(int(x) for x in c), -1)
        if target_points is not None and len(target_points):
            for u, v in px(np.asarray(target_points, np.float64).reshape(-1, 3)):
                cv2.circle(img, (int(u), int(v)), r + 2, (255, 255, 255), 1)
        if tgt is not None and ch is not None:
            (tu, tv), (cu, cv_) = px(tgt)[0], px(ch)[0]
            cv2.line(img, (int(cu), int(cv_)), (int(tu), int(tv)), (0, 160, 0), 2, cv2.LINE_AA)
        if tgt is not None:
            tu, tv = px(tgt)[0]
            cv2.drawMarker(img, (int(tu), int(tv)), (255, 0, 255), cv2.MARKER_CROSS, 14, 2)
        if ch is not None:
            cu, cv_ = px(ch)[0]
            cv2.circle(img, (int(cu), int(cv_)), 6, (0, 160, 0), -1)
        cv2.putText(img, label, (6, size - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        return img

    everything = np.concatenate([a for a in (pts, obs, cams, ch) if a is not None])
    close = pts if len(pts) > 1 else np.concatenate([pts, pts + 0.05])
    panels = [panel((0, 1), everything, "top (x, y): scene and cameras", True),
              panel((0, 1), close, "top (x, y): object", False), panel((0, 2), close, "side (x, z): object", False)]
    sep = np.zeros((size, 2, 3), np.uint8)
    out = np.concatenate([panels[0], sep, panels[1], sep, panels[2], sep, _colour_bar(size, lo, hi, "affordance")], 1)
    if title:
        bar = np.full((22, out.shape[1], 3), 255, np.uint8)
        cv2.putText(bar, title, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        out = np.concatenate([bar, out], 0)
    return out
