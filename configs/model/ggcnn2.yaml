# GG-CNN2 (Morrison et al., 2019); zoo/planar/ggcnn2.py.
# Every default lives in zoo/planar/hparams.py (PlanarHParams); this file documents them with the
# same nesting (a test checks the two agree).
_target_: zoo.planar.GGCNN2
_convert_: all            # groups arrive as plain dicts (checkpoints hold plain values)
input_mode: ${data.input}
fast_train: true          # fast training path (zoo/planar/fast_train.py): same function, gradients and parameters; false = the plain modules
targets:                  # target encoding
  max_width: 150.0        # opening (px) that width 1.0 stands for
  band: 0.3333333333333333  # graspable fraction of each rectangle's opening (1/3)
decoding:                 # maps -> rectangles
  quality_sigma: 2.0      # smoothing before peak finding
  angle_sigma: 2.0
  width_sigma: 1.0
  nms_window: 21          # peak suppression window (px)
  quality_threshold: 0.2
  jaw_ratio: 0.5          # decoded jaw = jaw_ratio * opening
optim:
  optimizer: adam         # adam | adamw (Adam's weight decay is an L2 term, AdamW's decoupled)
  lr: 1.0e-3
  weight_decay: 0.0
  scheduler: constant     # constant | cosine (decay over all optimiser steps to lr * min_lr_ratio)
  min_lr_ratio: 0.01
