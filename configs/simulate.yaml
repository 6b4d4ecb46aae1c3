# `zoo simulate ckpt=PATH`: execute a planar model's grasps in PyBullet and count the objects lifted
# (zoo/sim). Each object alone; `attempts` seeded poses per object; on each pose the model's
# `grasps_per_object` best grasps are each executed from the settled scene. Headline: top-1 success
# per pose (the best-ranked grasp executed once per pose); then no_grasp (poses with no grasp above
# the model's threshold), objects lifted within attempts x grasps_per_object tries, total success.
# Needs the sim extra: pip install -e ".[sim]".
defaults:
  - _self_
  - preset: null        # preset=thesis: the orthographic thread's 10 categories x 3 instances x 3 grasps (configs/preset/)

mode: protocol          # protocol: the grasping protocol below | false_positives: the rectangle metric's false positives (false_positives: below)
ckpt: ???               # a planar checkpoint (mode=false_positives: or oracle, the ground-truth labels themselves)
objects:                # aliases (zoo.sim.world.ALIASES), random_urdfs/NNN, synthetic/SHAPE[/INDEX], restaurant/CATEGORY[/INDEX], or a .urdf path
  - cube
  - jenga
  - lego
  - mug
  - duck
  - teddy
  - random_urdfs/000
  - random_urdfs/009
  - synthetic/box/0
  - synthetic/cylinder/1
  - synthetic/stick/0
  - synthetic/ring_handle/0
attempts: 3             # object poses per object (seeded)
grasps_per_object: 1    # ranked grasps tried on each pose (rank 1 is the top-1 metric; more ranks add tries)
seed: 0
report: top1            # top1: top-1 success per pose leads the table | thesis: object success and total success (preset=thesis)
images: true            # PNG of each camera view with the ranked grasps drawn
trial_path: restore     # restore: each grasp from the settled scene kept in memory (PyBullet saveState) | rebuild: rebuilt and settled again
views: top              # top (the depth camera) | ortho (GOOD's most informative orthographic view, zoo/sim/ortho.py)
ortho:                  # views=ortho settings
  order_bins: 15        # GOOD bins per side that rank the three views (15: GOOD's default)
  order: reference      # reference (PCL's GOOD: entropy, then increasing variance) | spatial | entropy
  pixel: null           # metres per view pixel; null = the camera's at the table (z / fx)
false_positives:        # mode=false_positives (zoo/sim/false_positives.py): on `scenes` single-object synthetic scenes the
                        # top-1 grasp is judged by the rectangle metric against the object's projected ground truth, executed
                        # (as rank 1 of the protocol) and checked against the analytic shape; FP rate = rectangle-correct
                        # grasps that fail / rectangle-correct grasps. Writes false_positives.{csv,md,json} and
                        # false_positives_scenes.csv; the ground truth uses the checkpoint's training generator (camera.match_ckpt).
  ckpts: null           # a list of checkpoints [P1,P2,...] measured in turn, one CSV row each (e.g. one per study row and seed); null: ckpt
  runs_dir: null        # or every run folder under this one with checkpoints/<checkpoint> (a sweep's runs/<study>/trial-NNNN), labelled by folder
  checkpoint: last.ckpt # the checkpoint file taken from each run of runs_dir; tested: the one its test_metrics.json names (test_best=true)
  scenes: 30            # shapes in turn, instances synthetic/SHAPE/0, /1, ...; poses from `seed`
  shapes: null          # null: the generator's SHAPES (box cylinder ellipse l_shape t_shape stick ring_handle); arc, wire may be named
  iou: 0.25             # rectangle metric: IoU above this ...
  angle: 30.0           # ... and angle difference below this (degrees) with some ground-truth rectangle
  geometric_angle: null # geometric check: closing direction within this of a graspable part's (degrees; null = angle)
  offset: 0.25          # geometric check: closing line within this fraction of the part's thickness of a ground-truth grasp centre
  max_tilt: 10.0        # degrees; scenes whose object settled more tilted (toppled) are left out of the counts
  labels: null          # one label per checkpoint for the table and CSV (null: the paths)
device: cpu
name: null              # run name; default simulate-<model>
runs_root: checkpoints  # results go to <runs_root>/<name>/<timestamp>/
run_dir: null           # set to pin the run directory

camera:
  # match_ckpt: read the training run's config.yaml next to the checkpoint (../config.yaml) and,
  # for synthetic training data, set the focal length so that pixels per metre at the table equal
  # the training camera's (f = image_size * camera_height / fov_metres); otherwise use the values below.
  match_ckpt: true
  size: [300, 300]      # image (H, W)
  height: 0.65          # camera above the table, metres (the synthetic generator's default)
  fov_metres: 0.45      # table width seen across the image (the synthetic generator's default)
  near: 0.05
  far: 2.0

gripper:
  max_opening: 0.12     # metres between the fingers
  finger_force: 40.0    # N per finger
  finger_speed: 0.15    # m/s
  contact_force: 5.0    # N on each finger ends the closing
  move_force: 500.0     # N, the base constraint's limit
  approach_speed: 0.25  # m/s
  lift_speed: 0.25      # m/s
  friction: 1.0

execution:
  grasp_depth: 0.025    # fingertips this far below the surface seen at the grasp centre
  table_clearance: 0.004
  approach_height: 0.12
  lift_height: 0.2
  hold_time: 0.5        # s after the lift
  success_height: 0.08  # the object's lowest point must be this high after the hold
  close_time: 1.0
  depth_window: 5       # pixels, median window of the grasp depth
  pose_jitter: 0.05     # object centre within this of the camera axis, metres
  depth_noise: 0.0      # Gaussian depth noise, metres
  stop_on_success: false # true: a rank that lifted the object is not tried on later poses (top-1 then undefined)

physics:
  time_step: 0.004166666666666667   # 1/240 s
  solver_iterations: 100
  gravity: 9.81
  settle_steps: 120
  drop_clearance: 0.002
  friction: 1.0
  table_rgba: [0.9, 0.9, 0.9, 1.0]  # plain table in the RGB image; null: PyBullet's checkered sample plane
