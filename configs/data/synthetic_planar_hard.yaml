# Harder procedural scenes for the Gaussian-GCNN ablation (datamodules/planar/synthetic.py):
# clutter (up to 6 objects that may rest on and occlude each other, ungraspable debris), thin
# and curved objects, 3x the depth noise, more missing depth and a steeper table.
defaults:
  - synthetic_planar
  - _self_

generator:
  min_objects: 2
  max_objects: 6
  shapes: [box, cylinder, ellipse, l_shape, t_shape, stick, ring_handle, arc, arc, wire, wire]
  overlap: 0.35          # fraction of a new object's footprint that may lie on earlier objects
  debris: [3, 12]        # small ungraspable bumps per scene
  noise_std: 0.003       # metres (default 0.001)
  hole_prob: 0.5         # missing depth at edges (default 0.35)
  hole_blobs: [3, 12]    # missing-depth blobs (default 1-6)
  tilt: 0.04             # table slope (default 0.02)
  min_gap_px: 1
