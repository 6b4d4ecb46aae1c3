# Gaussian-guided generative grasp CNN (Li et al., 2022); zoo/planar/gaussian_gcnn.py.
# Defaults are the full model; the ablation rows are configs/experiment/ablation_*.yaml.
# Every default lives in zoo/planar/hparams.py (GaussianGCNNHParams); this file documents them
# with the same nesting (a test checks the two agree).
_target_: zoo.planar.GaussianGCNN
_convert_: all            # lists arrive as plain Python lists (checkpoints hold plain values)
input_mode: ${data.input}
fast_train: true          # fast training path (zoo/planar/fast_train.py): same function, gradients and parameters; false = the plain modules
dcn: true                 # deformable convolutions in the last stage of the feature extractor
glff: true                # GLFF modules (global aggregation + local enhancement) while reconstructing
ggt: true                 # Gaussian-guided targets; false = GG-CNN targets (binary band, cos/sin 2θ)
scales: 3                 # output scales: 1 (full) or 3 (1/4, 1/2, full, each supervised)
angle_bins: 18            # K angle bins over [-90°, 90°) (ggt only)
angle_init: random        # start of the K-bin angle head: random | harmonic (one smooth function of the angle; ggt)
channels: 16              # stem width C; the network widens to 8C
dropout: 0.0              # before the heads
targets:                  # target encoding
  max_width: 150.0        # opening (px) that width 1.0 stands for
  band: 0.3333333333333333  # graspable fraction of each rectangle's opening (1/3)
  sigma_q: 0.3333333333333333  # σ of the quality Gaussian across the centre line, fraction of the opening (1/3, chosen on validation; ggt)
  sigma_a: 1.0            # σ of the angle-bin label, in bins (ggt)
  sigma_jaw: 1.0          # σ of the shallow decay along the jaw, multiple of the jaw size (ggt; .inf = none)
  angle_overlap: max      # where bands overlap, the angle label: max (bin-wise max of all; ggt) | best (the best-quality rectangle's)
loss:
  scale_weights: [1.0, 0.5, 0.25]   # loss weights of the full, 1/2, 1/4 scales
  head_weights: [1.0, 1.0, 1.0]     # loss weights of the quality, angle, width heads
  angle_loss: softmax_ce  # K-bin angle loss (ggt): softmax_ce (cross-entropy to the normalised label) | smooth_l1 (regress the labels)
  angle_reduction: sum    # over the K bins (ggt): sum | mean | energy (sum / the label's squared norm)
  angle_pixels: graspable # where the angle loss counts (ggt): graspable (inside a band) | all
  positive_weight: 1.0    # quality loss weight of graspable pixels (target > 0), others 1
decoding:                 # maps -> rectangles
  quality_sigma: 2.0      # smoothing before peak finding
  angle_sigma: 2.0        # smoothing of the angle maps (bin scores or cos/sin)
  width_sigma: 1.0
  nms_window: 21          # peak suppression (max-pool) window (px)
  quality_threshold: 0.2
  jaw_ratio: 0.5          # decoded jaw = jaw_ratio * opening
  angle_readout: soft     # soft (circular soft-argmax around the best bin) | argmax (ggt)
optim:
  optimizer: adam         # adam | adamw (Adam's weight decay is an L2 term, AdamW's decoupled)
  lr: 1.0e-3
  weight_decay: 0.0
  scheduler: constant     # constant | cosine (decay over all optimiser steps to lr * min_lr_ratio)
  min_lr_ratio: 0.01
