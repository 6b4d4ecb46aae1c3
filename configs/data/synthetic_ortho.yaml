# The procedural planar scenes seen as GOOD's most informative orthographic view, as
# `zoo simulate views=ortho` shows them to the model (zoo/ortho/training_views.py): one object
# per scene, back-projected, viewed from the camera's side at the camera's pixel size with the
# table as background; the labelled rectangles moved into the view.
#   python -m zoo fit data=synthetic_ortho
_target_: datamodules.planar.PlanarGraspDataModule
_convert_: all
source: synthetic
input: depth            # depth only: the view has no colour
image_size: 300
batch_size: 8
num_workers: 1
seed: ${seed}
n_train: 2000
n_val: 200
n_test: 200
augment:
  rotate: 180.0         # max rotation, degrees (uniform +-)
  scale: [0.9, 1.1]
  shift: 20.0           # max shift of the crop centre, pixels
generator_factory:      # the scene generator (data=synthetic_planar: the camera images)
  _target_: zoo.ortho.training_views.OrthoViewGenerator
  _partial_: true
generator:
  order_bins: 15        # GOOD bins that rank the views (as zoo.sim.ortho)
  min_objects: 1
  max_objects: 1
