# The Cornell Grasping Dataset as distributed (datamodules/planar/cornell.py). Required: data.root=/path/to/cornell
# Depth comes from pcdNNNNd.tiff, made once from the point clouds by `zoo data convert cornell ROOT`.
_target_: datamodules.planar.PlanarGraspDataModule
_convert_: all
source: cornell
root: null              # folder holding 01/ .. 10/ (pcdNNNNr.png, pcdNNNN.txt, pcdNNNNcpos.txt, ...)
input: depth            # depth | rgb | rgbd
image_size: 300         # crop side, native pixels (GG-CNN)
batch_size: 8
num_workers: 1
seed: ${seed}           # seeds the split
split: image            # image | object (object needs objects_csv: Cornell's names do not say the object)
folds: 1                # > 1: k-fold cross-validation, test on fold `fold`
fold: 0
val_fraction: 0.1
test_fraction: 0.1      # used when folds == 1
objects_csv: null       # image_id,object_id mapping file
crop: centre            # centre (image centre; default, label-free) | grasps (GT centre, as the references)
run_dir: ${run_dir}     # split.json is written here
augment:
  rotate: 180.0         # max rotation, degrees (uniform +-)
  scale: [0.9, 1.1]
  shift: 20.0           # max shift of the crop centre, pixels
