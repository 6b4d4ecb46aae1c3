# Procedural top-down depth scenes with analytic antipodal grasps (datamodules/planar/synthetic.py)
_target_: datamodules.planar.PlanarGraspDataModule
_convert_: all
source: synthetic
input: depth            # depth | rgb | rgbd
image_size: 300
batch_size: 8
num_workers: 1
seed: ${seed}
test_seed: null        # seed of the test scenes (null: seed); pin it to test every seed on the same images
n_train: 2000
n_val: 200
n_test: 200
augment:
  rotate: 180.0         # max rotation, degrees (uniform +-)
  scale: [0.9, 1.1]
  shift: 20.0           # max shift of the crop centre, pixels
generator: {}           # keyword arguments of SyntheticPlanarGenerator
