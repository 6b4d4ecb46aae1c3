# `zoo classify`: K-NN object classification on GOOD descriptors or GG-CNN-encoder features of the
# most informative orthographic depth view (zoo/ortho). Override anything on the command line:
#   python -m zoo classify data=synthetic_objects model.k=3 model.bins=150
#   python -m zoo classify objects=modelnet10 objects.root=/data/ModelNet10 model.feature=ggcnn ckpt=PATH
#   python -m zoo classify objects=restaurant objects.root=/data/restaurant eval.protocol=cv
# The dataset is the config group configs/objects/ (synthetic_objects | modelnet10 | restaurant),
# chosen with `objects=NAME` and tuned with `objects.KEY=VALUE`. `data=NAME` / `data.KEY=VALUE` are
# accepted as aliases of those (the `data` group itself belongs to `zoo fit`'s planar datasets).
defaults:
  - _self_
  - objects: synthetic_objects

seed: 0                 # seeds the train/test partition (eval.split_seed) and random GG-CNN weights
name: classify          # runs go to <runs_root>/<name>/<timestamp>/
runs_root: checkpoints
run_dir: null           # set to pin the run directory
ckpt: null              # model.feature=ggcnn: a trained planar checkpoint (zoo.load); null = random init (seeded)
model:
  feature: good         # good (GOOD descriptor) | ggcnn (GG-CNN encoder on the first depth view)
  k: 3                  # neighbours that vote (odd avoids most two-class ties)
  bins: 15              # good: bins per side of each projection (GOOD's default 15, 3*15^2 = 675 values);
                        # ggcnn: pixels per side of the rendered view before resizing to 300x300
  distance: chi2        # the chi-squared distance of GOOD (the only one)
eval:
  protocol: split       # split: the dataset's own train/test (ModelNet10) or a seeded stratified
                        #        partition by instance; cv: stratified k-fold cross-validation by instance
  test_fraction: 0.3    # split: test share of the instances of each class (datasets without a split)
  folds: 10             # cv: number of folds (10 as in the GOOD experiments)
  fold: null            # cv: evaluate only this fold (0-based, e.g. ${seed} in a study); null = every fold,
                        #     metrics pooled over all test predictions (each item predicted once)
  split_seed: ${seed}
  partitions: null      # a named scheme instead of protocol/folds/test_fraction (datamodules/objects/splits.py):
                        #   cv10 (10-fold CV by instance, the thesis's small/restaurant set) | holdout3x80 (3
                        #   seeded 80/20 partitions by instance, its ModelNet10 set) | any cvN / holdoutRxP;
                        #   eval.fold then picks one partition (0-based)
on_error: skip          # bad files: skip (counted in metrics.json) | raise
plot: true              # write confusion.png into the run directory
progress: true          # rich progress bar while loading data and computing features
