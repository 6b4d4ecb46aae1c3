# The restaurant object dataset of the GOOD papers: <root>/<Category>/.../*.pcd (datamodules/objects/)
_target_: datamodules.objects.RestaurantDataset
root: ???               # objects.root=/path/to/restaurant_objects
n_points: null          # subsample clouds to at most this many points; null keeps all
seed: 0
