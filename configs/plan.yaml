# `zoo plan ckpt=PATH [overrides]`: affordance-guided one-step view planning (Affordance-VP,
# zoo/tog/viewplan.py) on occluded synthetic TOG scenes (zoo/tog/scenes.py), evaluated as in
# GCNGrasp-VP (Tong et al., 2026): initial view -> TOG-v2 affordance + grasp scores -> plan ->
# next view -> rescore -> the top grasp; success = its ground-truth task label is 1.
# `zoo plan report [overrides]` (or report=true) runs every planner and writes the Markdown/JSON
# report and PNGs. Without a checkpoint: pipeline.affordance=oracle pipeline.scorer=oracle.
ckpt: null              # TOG checkpoint (TOG-v2 for affordance=model)
report: false           # true: all planners of pipeline.planners + report files; false: affordance_vp only
results: null           # RUN/plan_results.json: rebuild that run's plan_report.md/json from it (runs nothing)
device: cpu
threads: 1              # torch intra-op threads for the model (1: a 1-2 k-point cloud runs fastest on one thread, above all
                        # on a loaded machine, where parallel regions stall; 0 = torch's default)
seed: 0                 # depth noise and the random planner, per scene
images: 4               # scenes drawn as PNG (affordance field, target region, candidate cameras)
progress: true
name: null              # run name; default plan (or plan-report)
runs_root: checkpoints  # results go to <runs_root>/<name>/<timestamp>/
run_dir: null           # set to pin the run directory
differ_deg: 45.0        # two planners "choose different views" when their cameras are this far apart (seen from the object)

scenes:                 # zoo/tog/scenes.py SceneGenerator
  seed: 0
  family: default       # default | grazing | two_regions | self_occlusion | all (zoo/tog/scenes.py docstring)
  split: eval           # eval: instances first_instance.. | tune: instances tune_first_instance.. (choose planner.* there)
  classes: null         # null = all nine synthetic classes
  tasks: null           # null = every task a class affords
  pairs: null           # ["class-task", ...] instead of classes x tasks, e.g. [pan-pour,watering_can-dispense,brush-brush,cup-drink]
  instances: 2          # per class; ids from first_instance on
  first_instance: 100   # beyond the default training DataModule's 8 instances per class
  tune_first_instance: 200   # tuning scenes' instances (may not overlap the evaluation ones)
  ring: 24              # azimuths searched for the grazing / self_occlusion initial camera
  grazing_min_visibility: 0.05   # share of the task part a grazing camera still sees
  decoy_width: [0.16, 0.22]      # the large task-irrelevant box of grazing / two_regions (metres)
  decoy_margin: [0.03, 0.06]     # its top above the object's top (metres)
  hide_prob: 0.8        # probability of a box on the line of sight to the task part
  n_distractors: 2      # further boxes around the object
  camera_distance: 0.55
  camera_elevation_deg: [25.0, 45.0]
  clearance: 0.02
  cover_margin: [0.01, 0.03]
  box_width: [0.04, 0.16]
  box_depth: [0.03, 0.06]
  distractor_height: [0.06, 0.16]
  occluder_density: 25000.0
  n_points: 2048
  grasps_per_instance: 32
  render: null          # render_partial keyword arguments (image_size, fov_deg, noise_std, ...)

planner:                # zoo/tog/viewplan.py AffordanceVP (defaults and reasons in its docstring)
  percentile: 90.0
  eps: 0.02
  min_points: 4
  radius: 0.5
  n_candidates: 256
  min_elevation_deg: 15.0
  max_elevation_deg: 80.0
  w_orientation: 1.0
  w_occlusion: 1.0
  w_elevation: 0.1
  occlusion_angle_deg: 5.0
  occlusion_points: 20.0
  occlusion_margin: 0.03
  occlusion_softness: 0.01
  upsample_k: 3
  up: [0.0, 0.0, 1.0]
  cluster_backend: auto     # auto (open3d when it loads, else scikit-learn) | open3d | sklearn
  chunk_pairs: 65536        # candidate-obstacle pairs per vectorised block (speed only)

pipeline:               # zoo/tog/plan_pipeline.py PlanPipeline
  extra_views: 2        # views after the initial one (0-5)
  fusion: merge         # merge (union of all views) | replace (the newest view only)
  affordance: model     # model (TOG-v2's head) | oracle (ground-truth part field, the upper bound)
  scorer: model         # model (TOG score) | oracle (ground-truth labels)
  oracle_sigma: 0.03    # metres, width of the oracle affordance field
  visible_contacts: 1   # a candidate grasp needs this many observed contact points (0-2)
  use_class: true       # pass the object class to the model (segmentation + recognition given)
  oracle_candidates: 24 # cap positions the hindsight oracle evaluates
  planners: [none, random, uncertainty, affordance_vp, oracle]   # for report=true

uncertainty:            # the scene-uncertainty baseline's voxel grid
  voxel: 0.02
  half_extent: 0.15
  image_size: 64
  fov_deg: 45.0
  splat: 2             # pixels each occupied voxel covers around its centre (2: a 2 cm voxel at 0.4-0.7 m spans 2-4 px)
