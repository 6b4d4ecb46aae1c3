# @package _global_
# GG-CNN fitted on orthographic views (data=synthetic_ortho), sized for 2 CPU cores in a few minutes:
#   python -m zoo fit experiment=ortho_demo
#   python -m zoo simulate ckpt=RUN/checkpoints/last.ckpt preset=thesis views=ortho
# The scenes are rendered by a 192-px camera (2.34 mm per pixel at the table, the demo's), one object
# per scene, as GOOD's most informative view; the network is fitted on the central 96 x 96 crop of
# each view, where the object is. A single object covers a third of the grasp pixels that the
# demo's 1-3 objects do in a 192-px image (1.1% against 3.5%): on the whole view the quality map
# collapses towards 0 before it learns where the grasps are (maximum quality 0.02-0.07 after 40
# steps, below the 0.2 threshold, so no grasp at all in the simulator); the crop restores the
# demo's share (4.5%) and costs a quarter of the computation per step. The model is fully
# convolutional: `zoo simulate` shows it the whole 300-px view at the same pixel size.
defaults:
  - override /data: synthetic_ortho
  - _self_
name: ortho_demo
data:
  image_size: 96
  n_train: 1600
  n_val: 100
  batch_size: 8
  num_workers: 0
  generator:
    size: [192, 192]
trainer:
  max_epochs: 1
