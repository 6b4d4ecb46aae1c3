# `zoo predict ckpt=PATH input=FILE`: grasps of one depth image (.tiff metres, .png millimetres, .npy metres)
ckpt: ???
input: ???
rgb: null        # optional RGB image for rgb / rgbd models
n: 5             # grasps to return, best first
output: null     # overlay PNG; default <input stem>_grasps.png next to the input
device: cpu
