# Parametric objects of the 10 restaurant categories, random dimensions, seeded (datamodules/objects/)
_target_: datamodules.objects.SyntheticObjectDataset
n_per_class: 10         # instances per class
n_points: 1024          # points sampled per object surface
seed: 0                 # the data seed (fixed, so a study's repeats vary only the partition)
partial: false          # true: keep only the side visible from a random viewpoint
views_per_instance: 1   # items per instance (different rotations / viewpoints)
noise: 0.0              # Gaussian point noise, metres
classes: null           # a subset of the categories; null = all 10
