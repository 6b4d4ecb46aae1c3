# GOOD + chi2 K-NN: bins per projection side = 30..150 step 10 at K = 3, repeated over partitions
# (smoke: seeded stratified train/test partitions of the synthetic restaurant objects; full: the 10
# folds of a 10-fold cross-validation, one fold per seed), reported with the ANOVA / Kruskal-Wallis
# decision of zoo/stats.py, a plot of accuracy per bin count and the best run's confusion matrix.
#   zoo sweep sweeps/good_bins.yaml [size=full] && zoo sweep report sweeps/good_bins.yaml
# (full: fold `seed` of one cross-validation, split_seed 0). On the restaurant object dataset (as in the
# GOOD paper) add: objects=restaurant objects.root=PATH. The thesis's ModelNet10 scheme, 3 seeded 80/20
# partitions by instance, is eval.partitions=holdout3x80 with eval.fold=0..2 (studies/good_knn/run.py --set large).
study: good_bins
verb: classify
base: [objects=synthetic_objects, model.feature=good, model.k=3, plot=true]
sampler:
  type: repeat
  configs: [{model.bins: 30}, {model.bins: 40}, {model.bins: 50}, {model.bins: 60}, {model.bins: 70},
            {model.bins: 80}, {model.bins: 90}, {model.bins: 100}, {model.bins: 110}, {model.bins: 120},
            {model.bins: 130}, {model.bins: 140}, {model.bins: 150}]
  seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]
metric: instance_accuracy
direction: maximize
pruner: {type: none}
trials: 130
sizes:
  smoke: [objects.n_per_class=8, objects.n_points=512, objects.partial=true, eval.protocol=split, eval.test_fraction=0.25]
  full: [objects.n_per_class=40, objects.n_points=2048, objects.partial=true, objects.views_per_instance=3,
         eval.partitions=cv10, eval.split_seed=0, "eval.fold=${seed}"]
