"""Real camera frames for the planar models: camera description files, RGB-D frames as cameras
write them, and metric 6-DoF grasps.

A *camera file* (YAML or JSON) describes a pinhole RGB-D camera whose colour image is aligned to
its depth image (as RealSense's ``align`` and Kinect's registration produce)::

    fx: 615.0            # focal lengths, pixels
    fy: 615.0
    cx: 319.5            # principal point, pixels (pixel centres at integer coordinates)
    cy: 239.5
    depth_scale: 0.001   # metres per unit of an integer depth image (RealSense, Kinect: mm)
    depth_range: [0.1, 10.0]   # optional: plausible working distances, metres (default DEPTH_RANGE)
    pose:                # optional: camera-to-robot transform, 4x4 row-major (camera -> robot base)
      - [1, 0, 0, 0.5]
      - [0, -1, 0, 0.0]
      - [0, 0, -1, 0.7]
      - [0, 0, 0, 1]

:func:`predict_frame` shows the network the scene at the pixel size it was trained at: the frame
is resized so that one pixel spans the checkpoint's training pixel size (metres per pixel at the
working distance, recorded in the checkpoint as ``zoo_pixel_size``) at the working distance
(the median valid depth unless given), and cropped to the network's input size around the
image centre (or a given point). Grasps are mapped back to the original pixels and converted to
metres with the original intrinsics: the grasp centre back-projected at its depth, the opening
and finger size in metres, and a 6-DoF gripper pose (:func:`zoo.geometry.poses.grasp_pose`:
``+x`` closing, ``+z`` approach along the viewing ray direction of the optical axis) in the
camera frame, and in the robot frame when the camera file gives ``pose``.

Frames are checked at the door (:func:`read_frame`): an 8-bit depth image is refused (a camera
writes depth in 16 bits; 8 bits are a picture of depth, whose 255 steps span 0.255 m in
millimetres), and so is a frame whose median valid depth (after ``depth_scale``) lies outside
``depth_range`` (default :data:`DEPTH_RANGE`), which is what a wrong ``depth_scale`` gives; the
message names the file, the key and the distance it implies.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from datamodules.images import check_image_size, image_size, read_npy
from zoo.errors import DataError
from zoo.geometry.poses import grasp_pose
from zoo.imaging import inpaint_depth
from zoo.planar.decode import grasps_to_metric

__all__ = ["CameraInfo", "DEPTH_RANGE", "load_camera", "read_frame", "predict_frame", "frame_scale"]

#: the default plausible working distances of a depth camera, metres (``depth_range`` in a camera file)
DEPTH_RANGE = (0.1, 10.0)


@dataclass
class CameraInfo:
    """Pinhole intrinsics (pixels), the depth unit (metres per integer step) and the optional
    camera-to-robot pose (4x4)."""

    fx: float
    fy: float
    cx: float
    cy: float
    depth_scale: float = 0.001
    pose: np.ndarray | None = None
    source: str = ""
    depth_range: tuple[float, float] = DEPTH_RANGE

    def to_dict(self) -> dict:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "depth_scale": self.depth_scale,
                "depth_range": list(self.depth_range), "pose": None if self.pose is None else self.pose.tolist()}


def _number(value, where: str, key: str, positive: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise DataError(f"{where}: {key} must be a finite number, got {value!r}")
    if positive and not value > 0:
        raise DataError(f"{where}: {key} must be > 0, got {value!r}")
    return float(value)


def camera_from_dict(data: dict, where: str = "camera") -> CameraInfo:
    """A camera description mapping -> :class:`CameraInfo`; errors name ``where`` and the key."""
    if not isinstance(data, dict):
        raise DataError(f"{where}: expected a mapping with fx, fy, cx, cy, got {type(data).__name__}")
    intr = data.get("intrinsics", data) if isinstance(data.get("intrinsics"), dict) else data
    missing = [k for k in ("fx", "fy", "cx", "cy") if k not in intr]
    if missing:
        raise DataError(f"{where}: missing {', '.join(missing)} (pinhole intrinsics in pixels)")
    unknown = set(data) - {"fx", "fy", "cx", "cy", "depth_scale", "depth_range", "pose", "intrinsics", "width", "height",
                           "name"}
    if unknown:
        raise DataError(f"{where}: unknown keys {sorted(unknown)}; expected fx, fy, cx, cy, depth_scale, depth_range, pose")
    fx, fy = (_number(intr[k], where, k, positive=True) for k in ("fx", "fy"))
    cx, cy = (_number(intr[k], where, k) for k in ("cx", "cy"))
    scale = _number(data.get("depth_scale", 0.001), where, "depth_scale", positive=True)
    depth_range = data.get("depth_range", DEPTH_RANGE)
    if not isinstance(depth_range, (list, tuple)) or len(depth_range) != 2:
        raise DataError(f"{where}: depth_range must be [near, far] in metres, got {depth_range!r}")
    near, far = (_number(v, where, "depth_range", positive=True) for v in depth_range)
    if not near < far:
        raise DataError(f"{where}: depth_range must be [near, far] with near < far, got {list(depth_range)}")
    pose = data.get("pose")
    if pose is not None:
        try:
            pose = np.asarray(pose, dtype=np.float64)
        except (TypeError, ValueError):
            raise DataError(f"{where}: pose must be a 4x4 array of numbers") from None
        if pose.shape == (16,):
            pose = pose.reshape(4, 4)
        if pose.shape != (4, 4) or not np.isfinite(pose).all():
            raise DataError(f"{where}: pose must be a 4x4 camera-to-robot transform, got shape {pose.shape}")
        rot = pose[:3, :3]
        if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-4) or np.linalg.det(rot) < 0 \
                or not np.allclose(pose[3], [0, 0, 0, 1], atol=1e-9):
            raise DataError(f"{where}: pose is not a rigid transform (its 3x3 part must be a rotation, last row 0 0 0 1)")
    return CameraInfo(fx, fy, cx, cy, scale, pose, where, (near, far))


def load_camera(path: str | Path) -> CameraInfo:
    """Read a camera file (``.yaml`` / ``.yml`` / ``.json``); see the module docstring."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: camera file not found")
    try:
        size = image_size(path)
    except DataError:
        size = (0, 0)                   # an image with a damaged header is still an image
    if size is not None:
        raise DataError(f"{path}: is an image, not a camera file (a YAML or JSON file of fx, fy, cx, cy, "
                        "depth_scale); the image goes in input= (depth) or rgb= (colour)")
    try:
        text = path.read_bytes().decode("utf-8")
    except UnicodeDecodeError:
        raise DataError(f"{path}: not a text file, so not a YAML or JSON camera file (fx, fy, cx, cy, depth_scale)") from None
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            import yaml

            data = yaml.safe_load(text)
    except Exception as exc:
        raise DataError(f"{path}: not a readable camera file ({type(exc).__name__}: {str(exc).splitlines()[0]})") from None
    return camera_from_dict(data, str(path))


def read_frame(depth_path: str | Path, camera: CameraInfo, rgb_path: str | Path | None = None,
               max_pixels: int | None = None):
    """``(depth, rgb)``: depth in metres (float32, 0 where the camera saw nothing), RGB uint8 or None.

    Integer depth images (16-bit PNG, integer TIFF) are scaled by ``camera.depth_scale``; float
    images (TIFF, EXR, ``.npy``) are read as metres. The colour image must be aligned: same size.
    Either image of more than ``max_pixels`` pixels (default
    :data:`datamodules.images.MAX_IMAGE_PIXELS`) is refused from its header, before decoding.
    """
    depth_path = Path(depth_path)
    if not depth_path.is_file():
        raise DataError(f"{depth_path}: depth image not found")
    if depth_path.suffix.lower() == ".npy":
        d = read_npy(depth_path, max_pixels)
    else:
        check_image_size(depth_path, max_pixels)
        d = cv2.imread(str(depth_path), cv2.IMREAD_ANYDEPTH | cv2.IMREAD_UNCHANGED)
        if d is None:
            raise DataError(f"{depth_path}: not a readable image (corrupt or unsupported encoding)")
    if d.ndim == 3 and d.shape[-1] == 1:
        d = d[..., 0]
    if d.ndim != 2 or d.size == 0:
        raise DataError(f"{depth_path}: expected a single-channel (H, W) depth image, got shape {d.shape}")
    if d.dtype in (np.uint8, np.int8, np.bool_):
        raise DataError(f"{depth_path}: an 8-bit image is not a depth frame (256 steps of depth_scale "
                        f"{camera.depth_scale:g} m span {255 * camera.depth_scale:.4g} m); depth cameras write "
                        "16-bit PNG / TIFF or float images: an 8-bit one is a picture of depth (normalised or "
                        "colour-mapped), give the raw depth frame")
    integer = np.issubdtype(d.dtype, np.integer)
    if integer:
        d = d.astype(np.float64) * camera.depth_scale
    elif not np.issubdtype(d.dtype, np.floating):
        raise DataError(f"{depth_path}: expected integer or float depth, got dtype {d.dtype}")
    d = np.where(np.isfinite(d) & (d > 0), d, 0.0).astype(np.float32)
    if not (d > 0).any():
        raise DataError(f"{depth_path}: depth image has no valid (positive) pixel")
    median = float(np.median(d[d > 0]))
    near, far = camera.depth_range
    if not near <= median <= far:
        unit = (f"integer depth times depth_scale {camera.depth_scale:g} m of {camera.source or 'the camera file'}"
                if integer else "a float image is read as metres")
        fix = (f"is depth_scale right? (millimetres, as RealSense and Kinect write, are depth_scale: 0.001, which "
               f"puts the median at {median / camera.depth_scale * 0.001:.4g} m)" if integer
               else "convert the image to metres (or give the raw integer frame and the camera's depth_scale)")
        raise DataError(f"{depth_path}: the median valid depth is {median:.4g} m ({unit}), outside the plausible "
                        f"working distances depth_range [{near:g}, {far:g}] m; {fix}")
    rgb = None
    if rgb_path is not None:
        rgb_path = Path(rgb_path)
        if rgb_path.is_file():
            check_image_size(rgb_path, max_pixels)
        img = cv2.imread(str(rgb_path), cv2.IMREAD_COLOR) if rgb_path.is_file() else None
        if img is None:
            raise DataError(f"{rgb_path}: " + ("colour image not found" if not rgb_path.is_file() else "not a readable image"))
        if img.shape[:2] != d.shape:
            raise DataError(f"{rgb_path}: colour image is {img.shape[1]}x{img.shape[0]}, the depth image "
                            f"{d.shape[1]}x{d.shape[0]}; give a colour image aligned to the depth image")
        rgb = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    return d, rgb


def frame_scale(depth: np.ndarray, camera: CameraInfo, pixel_size: float | None,
                distance: float | None = None) -> tuple[float, float, float]:
    """``(kx, ky, distance)``: resize factors that make one pixel span ``pixel_size`` metres at the
    working ``distance`` (the median valid depth unless given); ``(1, 1, distance)`` without a pixel size."""
    valid = depth[depth > 0]
    z = float(distance) if distance is not None else float(np.median(valid))
    if not z > 0:
        raise DataError(f"distance must be > 0 metres, got {z}")
    near, far = camera.depth_range
    if distance is not None and not near <= z <= far:
        raise DataError(f"distance: {z:g} m is outside the camera's plausible working distances depth_range "
                        f"[{near:g}, {far:g}] m (distance is in metres)")
    if pixel_size is None:
        return 1.0, 1.0, z
    return (z / camera.fx) / pixel_size, (z / camera.fy) / pixel_size, z


def _model_side(model) -> tuple[int, int]:
    size = getattr(model, "input_size", (300, 300))
    return (int(size[0]), int(size[1])) if isinstance(size, (tuple, list)) else (int(size), int(size))


def predict_frame(model, depth: np.ndarray, camera: CameraInfo, rgb: np.ndarray | None = None, n: int = 5,
                  pixel_size: float | None = None, distance: float | None = None,
                  centre: tuple[float, float] | None = None, crop: bool = True) -> dict:
    """Grasps of one camera frame, in the original pixels and in metres.

    Args:
        model: a planar zoo model (``predict_grasps``).
        depth: ``(H, W)`` metres, 0 where missing; ``rgb``: aligned ``(H, W, 3)`` for rgb/rgbd models.
        camera: intrinsics (and optional camera-to-robot pose).
        pixel_size: metres per pixel the network was trained at (default: the checkpoint's
            ``pixel_size`` attribute; none: the frame is used at its own scale).
        distance: working distance in metres (default: median valid depth).
        centre: crop centre ``(u, v)`` in original pixels (default: the image centre).
        crop: crop to the network's input size (``False``: the whole resized frame).

    Returns a dict with ``grasps`` (best first; each with ``pixel`` (cx, cy, angle, width, jaw,
    quality in the original image), ``camera`` (centre, width, jaw in metres, 4x4 gripper pose)
    and ``robot`` when the camera has a pose), and ``view``: the scale factors, working distance,
    and the crop (in resized pixels) that the network saw.
    """
    if pixel_size is None:
        pixel_size = getattr(model, "pixel_size", None)
    if pixel_size is not None and not pixel_size > 0:
        raise DataError(f"pixel_size must be > 0 metres per pixel, got {pixel_size}")
    depth = np.asarray(depth, dtype=np.float32)
    h, w = depth.shape
    kx, ky, z = frame_scale(depth, camera, pixel_size, distance)
    nw, nh = max(1, int(round(w * kx))), max(1, int(round(h * ky)))
    kx, ky = nw / w, nh / h
    filled = inpaint_depth(depth)
    if (nw, nh) != (w, h):
        interp = cv2.INTER_AREA if kx * ky < 1 else cv2.INTER_LINEAR
        view_depth = cv2.resize(filled, (nw, nh), interpolation=interp)
        view_rgb = None if rgb is None else cv2.resize(rgb, (nw, nh), interpolation=interp)
    else:
        view_depth, view_rgb = filled, rgb
    # crop (resized pixels): the network's input size around the centre, inside the image
    sh, sw = _model_side(model)
    cu, cv_ = ((w - 1) / 2.0, (h - 1) / 2.0) if centre is None else (float(centre[0]), float(centre[1]))
    ru, rv = (cu + 0.5) * kx - 0.5, (cv_ + 0.5) * ky - 0.5
    if crop:
        cw, ch = min(sw, nw), min(sh, nh)
        x0 = int(np.clip(round(ru - (cw - 1) / 2.0), 0, nw - cw))
        y0 = int(np.clip(round(rv - (ch - 1) / 2.0), 0, nh - ch))
    else:
        x0, y0, cw, ch = 0, 0, nw, nh
    d_in = view_depth[y0:y0 + ch, x0:x0 + cw]
    c_in = None if view_rgb is None else view_rgb[y0:y0 + ch, x0:x0 + cw]
    mode = getattr(model.hparams, "input_mode", "depth")
    rows = model.predict_grasps(d_in if mode != "rgb" else None, rgb=c_in if mode != "depth" else None, n=n)
    rows = np.asarray(rows, dtype=np.float64).reshape(-1, 6)
    # back to original pixels: centre, and the opening / jaw directions (anisotropic scaling)
    u = (rows[:, 0] + x0 + 0.5) / kx - 0.5
    v = (rows[:, 1] + y0 + 0.5) / ky - 0.5
    ca, sa = np.cos(rows[:, 2]), np.sin(rows[:, 2])
    ax, ay = ca / kx, -sa / ky                        # grasp axis (image x right, y down), original pixels
    jx, jy = sa / kx, ca / ky                         # jaw axis
    angle = np.arctan2(-ay, ax)
    angle = (angle + np.pi / 2) % np.pi - np.pi / 2
    width = rows[:, 3] * np.hypot(ax, ay)
    jaw = rows[:, 4] * np.hypot(jx, jy)
    pix = np.stack([u, v, angle, width, jaw, rows[:, 5]], -1)
    metric = grasps_to_metric(pix, depth, camera.fx, camera.fy, camera.cx, camera.cy)
    grasps = []
    for p, m in zip(pix, metric):
        g = {"pixel": dict(zip(("cx", "cy", "angle", "width", "jaw", "quality"), map(float, p)))}
        if np.isfinite(m[:3]).all():
            centre_c = m[:3]
            closing = np.array([np.cos(p[2]) / camera.fx, -np.sin(p[2]) / camera.fy, 0.0])
            approach = np.array([0.0, 0.0, 1.0])
            pose_c = grasp_pose(centre_c, closing, approach)
            g["camera"] = {"centre": centre_c.tolist(), "width": float(m[4]), "jaw": float(m[5]), "pose": pose_c.tolist()}
            if camera.pose is not None:
                pose_r = camera.pose @ pose_c
                centre_r = camera.pose[:3, :3] @ centre_c + camera.pose[:3, 3]
                g["robot"] = {"centre": centre_r.tolist(), "pose": pose_r.tolist()}
        grasps.append(g)
    return {"grasps": grasps,
            "view": {"pixel_size": pixel_size, "distance": z, "scale": [kx, ky], "resized": [nw, nh],
                     "crop": [x0, y0, cw, ch], "frame_pixel_size": [z / camera.fx, z / camera.fy]}}
