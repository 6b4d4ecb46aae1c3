"""Small copies of the datasets a user brings, in their distributed layouts, for the README commands.

Cornell, Jacquard and TaskGrasp reuse the repository's own writers, looked up by name wherever
they live (``tests/`` or ``datamodules/``, which are being reorganised); ModelNet10 ``.off`` and
restaurant ``.pcd`` files are short enough to write here.
"""
from __future__ import annotations

import importlib
import importlib.util
import re
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent


def find_function(name: str):
    """The function or class ``name`` defined at module level in ``tests/*.py`` or ``datamodules/**/*.py``."""
    pattern = re.compile(rf"^(?:def|class) {re.escape(name)}\b", re.M)
    here = Path(__file__).resolve()
    candidates = sorted((REPO / "tests").glob("*.py")) + sorted((REPO / "datamodules").rglob("*.py"))
    for path in candidates:
        if path.resolve() == here or not pattern.search(path.read_text(errors="replace")):
            continue
        rel = path.relative_to(REPO).with_suffix("")
        if rel.parts[0] == "datamodules":
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            module = importlib.import_module(".".join(parts))
        else:
            key = f"_readme_{rel.name}"
            module = sys.modules.get(key)
            if module is None:
                spec = importlib.util.spec_from_file_location(key, path)
                module = importlib.util.module_from_spec(spec)
                sys.modules[key] = module
                spec.loader.exec_module(module)
        return getattr(module, name)
    raise ImportError(f"no function or class {name} in tests/ or datamodules/")


def write_cornell(root: Path, n: int = 12) -> Path:
    """``n`` synthetic scenes in Cornell's layout (``01/pcd0100r.png``, ``pcd0100.txt``, ``cpos``/``cneg``,
    ``pcd0100d.tiff``) at 160 x 120, plus its ``objects.csv`` (``image_id,object_id``)."""
    make = find_function("make_cornell_dataset")
    generator = find_function("SyntheticPlanarGenerator")
    make(root, n, generator(size=(120, 160), seed=3), progress=False)
    return root


def write_jacquard(root: Path, objects: int = 10) -> Path:
    """One 128 x 128 image per object in Jacquard's layout, inside a ``Jacquard_Dataset_0`` part."""
    write = find_function("write_jacquard_sample")
    generator = find_function("SyntheticPlanarGenerator")
    gen = generator(size=(128, 128), seed=5)
    for k in range(objects):
        s = gen.sample(k)
        depth = np.where(s["depth"] > 0, s["depth"], 0.8).astype(np.float32)
        write(root / "Jacquard_Dataset_0", f"{k:02d}a1b2c3", 0, depth, s["rgb"], s["grasps"])
    return root


def write_taskgrasp(root: Path) -> Path:
    """TaskGrasp's layout (``scans/``, ``task1_results.txt``, ``task2_results.txt``,
    ``splits_final/{i,o,t}/<fold>/``), 4 folds."""
    find_function("write_taskgrasp_fixture")(root, per_class=2, grasps_per_object=8, n_points=512, folds=4, task1=True)
    return root


def _box_mesh(size) -> tuple[np.ndarray, np.ndarray]:
    v = (np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float) - 0.5) * np.asarray(size, float)
    f = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1),
         (2, 3, 7), (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    return v, np.asarray(f)


MODELNET_SHAPES = {"bed": (2.0, 1.4, 0.5), "chair": (0.5, 0.5, 1.0), "desk": (1.4, 0.7, 0.75)}


def write_modelnet10(root: Path, train: int = 4, test: int = 2) -> Path:
    """``<root>/<class>/{train,test}/<class>_NNNN.off``: boxes of class-specific proportions."""
    rng = np.random.default_rng(0)
    for cls, size in MODELNET_SHAPES.items():
        k = 1
        for subset, count in (("train", train), ("test", test)):
            folder = root / cls / subset
            folder.mkdir(parents=True, exist_ok=True)
            for _ in range(count):
                v, f = _box_mesh(np.asarray(size) * rng.uniform(0.9, 1.1, 3))
                text = [f"OFF\n{len(v)} {len(f)} 0\n"] + [f"{a:.5f} {b:.5f} {c:.5f}\n" for a, b, c in v]
                text += [f"3 {a} {b} {c}\n" for a, b, c in f]
                (folder / f"{cls}_{k:04d}.off").write_text("".join(text))
                k += 1
    return root


RESTAURANT_SHAPES = {"Bottle": (0.07, 0.07, 0.25), "Plate": (0.25, 0.25, 0.02), "Vase": (0.12, 0.12, 0.18)}


def write_restaurant(root: Path, instances: int = 4, views: int = 2, points: int = 400) -> Path:
    """``<root>/<Category>/<instance>/<view>.pcd`` ASCII clouds (PCD v0.7, x y z) on box surfaces."""
    rng = np.random.default_rng(1)
    for cat, size in RESTAURANT_SHAPES.items():
        for i in range(instances):
            folder = root / cat / f"{cat.lower()}_{i}"
            folder.mkdir(parents=True, exist_ok=True)
            dims = np.asarray(size) * rng.uniform(0.85, 1.15, 3)
            for v in range(views):
                p = rng.uniform(-0.5, 0.5, (points, 3))
                axis = rng.integers(0, 3, points)
                p[np.arange(points), axis] = rng.choice([-0.5, 0.5], points)       # on a face
                xyz = p * dims + rng.normal(0, 0.001, (points, 3))
                header = ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\n"
                          f"TYPE F F F\nCOUNT 1 1 1\nWIDTH {points}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\n"
                          f"POINTS {points}\nDATA ascii\n")
                (folder / f"view{v}.pcd").write_text(header + "".join(f"{x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in xyz))
    return root


def write_depth_tiff(path: Path, size: int = 160) -> Path:
    """A float32 depth image in metres (``.tiff``): a table with two boxes on it."""
    import cv2

    d = np.full((size, size), 0.65, np.float32)
    d[40:90, 30:60] = 0.60
    d[100:130, 80:140] = 0.62
    if not cv2.imwrite(str(path), d):
        raise OSError(f"could not write {path}")
    return path


def write_camera_frame(folder: Path) -> Path:
    """A RealSense-style RGB-D frame: ``depth.png`` (uint16 mm, 0 = hole), ``color.png``, ``camera.yaml``."""
    folder.mkdir(parents=True, exist_ok=True)
    find_function("render_frame")(folder)
    return folder


def write_object_ply(path: Path) -> Path:
    """A point cloud in metres (``.ply``, no normals): a box with a rod and a knob."""
    from zoo.interop.clouds import write_ply

    points, _ = find_function("make_object")(density=8e4)
    write_ply(path, points)
    return path


def write_foreign_grconvnet(path: Path, channels: int = 8) -> Path:
    """A state dict of the original GR-ConvNet (RGB-D, ``channels`` wide), as its training scripts save."""
    import torch

    torch.manual_seed(0)
    net = find_function("GenerativeResnet")(input_channels=4, channel_size=channels)
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save(net.eval().state_dict(), path)
    return path


# the files a command names, at that path in its working directory
FILES = {"depth.tiff": write_depth_tiff, "object.ply": write_object_ply, "camera-frame": write_camera_frame,
         "path/to/epoch_30_iou_0.97": write_foreign_grconvnet}

WRITERS = {"cornell": write_cornell, "jacquard": write_jacquard, "taskgrasp": write_taskgrasp,
           "ModelNet10": write_modelnet10, "restaurant": write_restaurant}
