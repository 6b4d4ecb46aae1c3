# The Jacquard dataset as distributed (datamodules/planar/jacquard.py). Required: data.root=/path/to/jacquard
_target_: datamodules.planar.PlanarGraspDataModule
_convert_: all
source: jacquard
root: null              # folder holding the object folders (possibly inside Jacquard_Dataset_N/ parts)
input: depth            # depth | rgb | rgbd
image_size: 300         # the 1024 x 1024 images are resized to this side (GG-CNN)
batch_size: 8
num_workers: 1
seed: ${seed}           # seeds the split
split: image            # image | object (objects = Jacquard's object folders)
folds: 1                # > 1: k-fold cross-validation, test on fold `fold`
fold: 0
val_fraction: 0.1
test_fraction: 0.1      # used when folds == 1
objects_csv: null       # optional image_id,object_id mapping overriding the folder names
crop: centre            # the whole image is seen: centre and grasps give the same crop here
run_dir: ${run_dir}     # split.json is written here
augment:
  rotate: 180.0
  scale: [0.9, 1.1]
  shift: 20.0
