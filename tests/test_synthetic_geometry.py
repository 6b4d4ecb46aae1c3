"""The synthetic geometry (datamodules.geometry) apart from the sources that sample it.

The geometry's pieces make the scenes the sources serve; the names the sources kept are the
geometry's own objects, and the names that moved are still importable from the old modules with a
DeprecationWarning naming their new module.
"""
from __future__ import annotations

import importlib
import warnings

import numpy as np
import pytest

from datamodules.geometry import antipodal, parts, planar_grasps, planar_scenes, shapes, tabletop, tog_objects, views
from datamodules.geometry.planar_grasps import GraspRules
from datamodules.geometry.planar_scenes import SyntheticPlanarGenerator
from datamodules.geometry.tabletop import DepthSensor, Tabletop
from datamodules.geometry.tog_objects import SyntheticTOGObjects

#: (old module, name, new module) of every name that moved
MOVED = [
    ("datamodules.planar.synthetic", "Camera", tabletop),
    ("datamodules.planar.synthetic", "draw_shape", shapes),
    ("datamodules.planar.synthetic", "HalfJaw", shapes),
    *[("datamodules.planar.shapes", n, shapes) for n in ("SHAPES", "EXTRA_SHAPES", "HalfJaw", "draw_shape")],
    *[("datamodules.tog.synthetic", n, parts)
      for n in ("CLASS_SPECS", "Primitive", "class_parts", "sample_surface", "task_labels")],
    *[("datamodules.tog.synthetic", n, antipodal) for n in ("grasp_regions", "held_parts", "antipodal_grasps")],
    *[("datamodules.tog.synthetic", n, views) for n in ("PartialView", "render_partial", "hemisphere_cameras")],
    ("datamodules.tog.synthetic", "TOGInstance", tog_objects),
]

#: (old module, name, new module) of the names the sources keep as their own API (no warning)
KEPT = [
    ("datamodules.planar.synthetic", "SyntheticPlanarGenerator", planar_scenes),
    ("datamodules.planar.synthetic", "SHAPES", shapes),
    ("datamodules.planar.synthetic", "EXTRA_SHAPES", shapes),
    *[("datamodules.tog.synthetic", n, parts) for n in ("CLASSES", "TASKS", "PARTS", "TASK_PARTS")],
    ("datamodules.planar", "Camera", tabletop),
    ("datamodules.planar", "draw_shape", shapes),
    ("datamodules.tog", "render_partial", views),
]


@pytest.mark.parametrize("old, name, new", MOVED, ids=[f"{o}.{n}" for o, n, _ in MOVED])
def test_moved_names_warn_and_are_the_geometry_objects(old, name, new):
    module = importlib.import_module(old)
    with pytest.warns(DeprecationWarning, match=rf"{old}\.{name} .*import it from {new.__name__}"):
        obj = getattr(module, name)
    assert obj is getattr(new, name)
    with pytest.warns(DeprecationWarning):  # the `from ... import` form goes through the same hook
        exec(f"from {old} import {name}", {})
    assert name in dir(module)


@pytest.mark.parametrize("old, name, new", KEPT, ids=[f"{o}.{n}" for o, n, _ in KEPT])
def test_kept_names_are_plain_reexports(old, name, new):
    module = importlib.import_module(old)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        obj = getattr(module, name)
    assert obj is getattr(new, name)


def test_unknown_names_of_the_old_modules_are_attribute_errors():
    for old in ("datamodules.planar.synthetic", "datamodules.planar.shapes", "datamodules.tog.synthetic"):
        with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
            getattr(importlib.import_module(old), "not_a_name")


def test_a_planar_scene_is_made_of_the_geometry_pieces():
    """``sample(i)`` is the pieces applied in turn to the scene's stream: the table, the layout, the
    grasp rules and the sensor give the very arrays of the generator."""
    gen = SyntheticPlanarGenerator(size=(96, 128), seed=3, overlap=0.3, debris=(1, 3))
    cam = gen.camera
    table, sensor = Tabletop(gen.size, cam, gen.margin_px, gen.min_gap_px, gen.overlap), \
        DepthSensor(gen.size, gen.seed, gen.noise_std, gen.hole_prob, gen.hole_blobs)
    rules = GraspRules(gen.size, gen.max_opening_px, gen.margin_px, gen.jaw_ratio, gen.jaw_range_px, exclusive=True)
    compared = 0
    for index in range(4):
        rng = np.random.default_rng([gen.seed, index])
        gx, gy = rng.uniform(-gen.tilt, gen.tilt, 2)
        plane = table.table_depth(gx, gy)
        objects, height, mask = table.place(rng, gen.shapes, int(rng.integers(gen.min_objects, gen.max_objects + 1)),
                                            plane)
        table.scatter_debris(rng, mask, height, gen.debris)
        grasps, owner, rot_ok = rules.positives(rng, objects, mask, height)
        if not objects or not len(grasps):
            continue  # the generator draws again from the same stream: not rebuilt here
        negatives = rules.negatives(rng, objects, grasps, rot_ok, mask)
        depth = sensor.depth(rng, plane - height)
        rgb = sensor.colour(rng, objects, mask, height, debris=True)
        s = gen.sample(index)
        for key, value in (("mask", mask), ("grasps", grasps), ("grasp_object", owner), ("negatives", negatives),
                           ("depth", depth), ("rgb", rgb)):
            assert np.array_equal(s[key], value), key
        assert s["shapes"] == [o.shape.name for o in objects]
        # every positive's centre lies on its own object
        centres = np.rint(grasps[:, :2]).astype(int)
        assert (mask[centres[:, 1], centres[:, 0]] == owner).all()
        compared += 1
    assert compared >= 3


def test_grasp_rules_alone_give_the_generators_object_grasps():
    gen = SyntheticPlanarGenerator(size=(120, 120), margin_px=4.0, jaw_ratio=0.4, max_opening_px=90)
    rules = GraspRules((120, 120), 90.0, 4.0, 0.4, (4.0, 80.0))
    for name in shapes.SHAPES + shapes.EXTRA_SHAPES:
        shape = shapes.draw_shape(name, np.random.default_rng([1, len(name)]))
        a = gen.object_grasps(shape, 60.2, 59.7, 0.4, 800.0, np.random.default_rng(0))
        b = rules.object_grasps(shape, 60.2, 59.7, 0.4, 800.0, np.random.default_rng(0))
        assert all(np.array_equal(x, y) for x, y in zip(a, b)), name
        assert len(b[0]) and (b[0][:, 3] <= 90.0).all(), name
        assert gen.half_jaw(800.0)(0.02) == rules.half_jaw(800.0)(0.02)
    assert np.array_equal(planar_grasps.finger_points(a[0]), gen.finger_points(a[0]))


def test_tog_source_instances_are_the_geometry_instances():
    from datamodules.tog.synthetic import SyntheticTOGGenerator

    src = SyntheticTOGGenerator(seed=4, n_instances_per_class=1, n_points=256, grasps_per_instance=8, n_views=1)
    geo = SyntheticTOGObjects(seed=4, n_instances_per_class=1, n_points=256, grasps_per_instance=8, n_views=1)
    assert isinstance(src, SyntheticTOGObjects) and not hasattr(geo, "samples")
    assert src.instance_ids() == geo.instance_ids()
    for cls in ("mug", "knife"):
        a, b = src.instance(cls, 0), geo.instance(cls, 0)
        for f in ("points", "normals", "part_labels", "grasps", "widths", "contacts", "held"):
            assert np.array_equal(getattr(a, f), getattr(b, f)), (cls, f)
        assert all(np.array_equal(x, y) for va, vb in zip(a.views, b.views) for x, y in zip(va, vb))
        assert np.array_equal(a.labels("handover"), parts.task_labels(cls, "handover", b.held))
