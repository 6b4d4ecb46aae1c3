# GOOD + chi2 K-NN: number of neighbours K = 1..11 (odd) at 150 bins, repeated over partitions
# (smoke: 5 seeded stratified train/test partitions of the synthetic restaurant objects; full: the 10
# folds of a 10-fold cross-validation, one fold per seed), reported with the ANOVA / Kruskal-Wallis
# decision of zoo/stats.py, a plot of accuracy per K and the best run's confusion matrix.
#   zoo sweep sweeps/good_k.yaml [size=full] && zoo sweep report sweeps/good_k.yaml
# (full: fold `seed` of one cross-validation, split_seed 0). On the restaurant object dataset (as in the
# GOOD paper) add: objects=restaurant objects.root=PATH. The thesis's ModelNet10 scheme, 3 seeded 80/20
# partitions by instance, is eval.partitions=holdout3x80 with eval.fold=0..2 (studies/good_knn/run.py --set large).
study: good_k
verb: classify
base: [objects=synthetic_objects, model.feature=good, model.bins=150, plot=true]
sampler:
  type: repeat
  configs: [{model.k: 1}, {model.k: 3}, {model.k: 5}, {model.k: 7}, {model.k: 9}, {model.k: 11}]
  seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
metric: instance_accuracy
direction: maximize
pruner: {type: none}
trials: 60
sizes:
  smoke: [objects.n_per_class=8, objects.n_points=512, objects.partial=true, eval.protocol=split, eval.test_fraction=0.25]
  full: [objects.n_per_class=40, objects.n_points=2048, objects.partial=true, objects.views_per_instance=3,
         eval.partitions=cv10, eval.split_seed=0, "eval.fold=${seed}"]
