# ModelNet10: <root>/<class>/{train,test}/<class>_NNNN.off, sampled on the surface (datamodules/objects/)
_target_: datamodules.objects.ModelNet10Dataset
root: ???               # objects.root=/path/to/ModelNet10
n_points: 2048
seed: 0
subsets: [train, test]
classes: null
max_per_class: null     # cap files per class and subset for quick runs
