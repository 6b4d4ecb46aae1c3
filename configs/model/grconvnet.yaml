# GR-ConvNet (Kumra et al., 2020); zoo/planar/grconvnet.py.
_target_: zoo.planar.GRConvNet
input_mode: ${data.input}
channels: 32              # channel width C of the first layer (widens to 2C, 4C); 32 in the paper
dropout: 0.1              # before the heads
max_width: 150.0          # opening (px) that width 1.0 stands for
lr: 1.0e-3
weight_decay: 0.0
quality_sigma: 2.0        # smoothing before peak finding
angle_sigma: 2.0
width_sigma: 1.0
nms_window: 21            # peak suppression (max-pool) window (px)
quality_threshold: 0.2
jaw_ratio: 0.5            # decoded jaw = jaw_ratio * opening
band: 0.333333            # graspable fraction of each rectangle's opening
