# @package _global_
# Procedural part-labelled objects, tasks and antipodal 6-DoF grasps (datamodules/tog/synthetic.py)
# for task-oriented grasping. Sized for 2 CPU cores: 9 classes x 8 instances, a few hundred samples.
data:
  _target_: datamodules.tog.TOGDataModule
  _convert_: all
  source: synthetic
  split: instance         # instance | task | class (held out, as TaskGrasp's i / t / o protocols)
  folds: 4
  fold: 0
  views: complete         # complete | partial (views rendered from cameras on a hemisphere)
  num_points: 1024
  grasps_per_sample: 32
  batch_size: 8
  num_workers: 0
  seed: ${seed}
  test_seed: null          # seed of the benchmark and test fold (null: seed); pin it to test every seed on the same samples
  graph: data             # semantic graph for model.graph=data: data | shuffled (control: edges redrawn at random) | none
  graph_seed: null         # seed of the shuffled graph (null: seed)
  n_instances_per_class: 8   # scale up for a larger benchmark
  n_views: 2                 # partial views per instance (views=partial)
  n_surface_points: 2048     # points of a complete cloud
  n_incompatible_tasks: 1    # all-negative tasks per instance
  val_fraction: 0.1
  augment:
    rotate_z: 180.0       # degrees, uniform +- (points and grasps together), train only
    jitter: 0.002         # metres
    jitter_clip: 0.005
  generator: {}           # render: {...}, cameras: {...}, grasping: {...} (see SyntheticTOGGenerator)
monitor:
  metric: val/instance_map
  mode: max
