# @package _global_
# The TaskGrasp dataset as released (datamodules/tog/taskgrasp.py). Required: data.root=/path/to/taskgrasp
# (scans/, task2_results.txt, splits_final/{i,o,t}/<fold>/{train,val,test}_split.txt).
data:
  _target_: datamodules.tog.TOGDataModule
  _convert_: all
  source: taskgrasp
  root: null
  split: instance         # instance | task | class -> splits_final/i | t | o
  folds: 4                # the release has 4 folds per protocol
  fold: 0
  views: complete
  num_points: 1024
  grasps_per_sample: 32
  batch_size: 8
  num_workers: 0
  seed: ${seed}
  test_seed: null          # seed of the benchmark and test fold (null: seed); pin it to test every seed on the same samples
  graph: data             # ROOT/knowledge_graph/*.tsv|*.txt edge lists for model.graph=data: data | shuffled (control: edges redrawn at random) | none
  graph_seed: null         # seed of the shuffled graph (null: seed)
  max_cloud_points: 16384 # clouds subsampled on load
  stage2: auto            # ROOT/task1_results.txt -> val|test/*_map_stage2 beside *_map_all (auto | required | off)
  augment:
    rotate_z: 180.0
    jitter: 0.002
    jitter_clip: 0.005
monitor:
  metric: val/instance_map
  mode: max
