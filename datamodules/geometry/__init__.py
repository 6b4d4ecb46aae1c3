"""The procedural geometry of the synthetic sources: shapes, objects, scenes and their ground truth.

The synthetic DataModule sources sample it (:mod:`datamodules.planar.synthetic`,
:mod:`datamodules.tog.synthetic`); the simulator (:mod:`zoo.sim`), the orthographic training
views (:mod:`zoo.ortho.training_views`) and the view-planning scenes (:mod:`zoo.tog.scenes`)
import it directly, never a dataset module. It imports no other module of :mod:`datamodules`, no
Lightning and no DataModule (contract ``geometry`` in ``pyproject.toml``): only numpy, OpenCV,
:mod:`zoo.geometry` (rectangles, poses) and :mod:`zoo.errors`.

Planar scenes (a table seen straight down, grasp rectangles in pixels):

- :mod:`~datamodules.geometry.shapes` — the object shapes (:func:`~datamodules.geometry.shapes.draw_shape`):
  dimensions, top-down height profile, grasps in the local metric frame;
- :mod:`~datamodules.geometry.tabletop` — the camera (``Camera``), the table and the layout of
  objects on it (``Tabletop``), the depth sensor and colour image (``DepthSensor``);
- :mod:`~datamodules.geometry.planar_grasps` — the pixel rules of the ground truth (``GraspRules``:
  positives, negatives, one object's rectangles);
- :mod:`~datamodules.geometry.planar_scenes` — ``SyntheticPlanarGenerator``, a scene per
  ``(seed, index)`` made of the pieces above.

Task-oriented objects (part-labelled clouds, 6-DoF grasps in metres):

- :mod:`~datamodules.geometry.parts` — classes, parts, tasks, primitives, surface sampling, task labels;
- :mod:`~datamodules.geometry.antipodal` — antipodal grasps, gripper regions, held parts;
- :mod:`~datamodules.geometry.views` — partial views (z-buffer) and hemisphere cameras;
- :mod:`~datamodules.geometry.tog_objects` — ``SyntheticTOGObjects``, an instance per ``(seed, class, k)``.
"""
