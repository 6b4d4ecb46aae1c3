# @package _global_
# The orthographic-view grasping experiment of the thesis thread, as a `zoo simulate` preset:
# 10 restaurant categories x 3 instances (meshes of datamodules/objects.py's parametric objects,
# zoo/sim/world.py restaurant_pieces), each placed 3 times at seeded poses with the model's best
# grasp executed each time: 3 grasps per object, 90 in all. Object success = objects lifted at
# least once; total success = successful grasps / 90 (here every grasp is executed, so
# stop_on_success is off). Run it with both pipelines on the same objects and poses:
#   python -m zoo simulate ckpt=PATH preset=thesis views=ortho
#   python -m zoo simulate ckpt=PATH preset=thesis views=top
objects:
  - restaurant/bottle/0
  - restaurant/bottle/1
  - restaurant/bottle/2
  - restaurant/bowl/0
  - restaurant/bowl/1
  - restaurant/bowl/2
  - restaurant/flask/0
  - restaurant/flask/1
  - restaurant/flask/2
  - restaurant/fork/0
  - restaurant/fork/1
  - restaurant/fork/2
  - restaurant/knife/0
  - restaurant/knife/1
  - restaurant/knife/2
  - restaurant/mug/0
  - restaurant/mug/1
  - restaurant/mug/2
  - restaurant/plate/0
  - restaurant/plate/1
  - restaurant/plate/2
  - restaurant/spoon/0
  - restaurant/spoon/1
  - restaurant/spoon/2
  - restaurant/teapot/0
  - restaurant/teapot/1
  - restaurant/teapot/2
  - restaurant/vase/0
  - restaurant/vase/1
  - restaurant/vase/2
attempts: 3
grasps_per_object: 1
report: thesis          # the table leads with the thesis's object success and total success
images: false
execution:
  stop_on_success: false
