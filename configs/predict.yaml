# `zoo predict ckpt=PATH input=FILE`: grasps of one depth image (.tiff metres, .png millimetres, .npy metres)
# `zoo predict ckpt=PATH input=DIR` or `input='dir/*.png'`: streaming, one JSON line per image in output=FILE.jsonl
ckpt: ???
input: ???
rgb: null        # optional RGB image for rgb / rgbd models (single-file mode only)
n: 5             # grasps to return, best first
max_megapixels: 100  # larger input images (width x height, read from the file's header) are refused before decoding
vis: grasps      # single file: grasps (the overlay) | maps (the overlay beside the quality, angle and width maps, colour bars)
output: null     # single file: overlay PNG (default <input stem>_grasps.png next to the input);
                 # streaming: .jsonl file (default grasps.jsonl in the input directory)
device: cpu
batch_size: 8    # streaming: images per forward pass (equally sized images share one batch)
fast: true       # use the fast inference network (zoo.planar.fast); false runs the training network
progress: true   # streaming: rich progress bar on stderr
camera: null     # camera file (YAML/JSON: fx, fy, cx, cy, depth_scale, optional pose): metric 6-DoF grasps
pixel_size: null # camera mode: metres per pixel the network was trained at (default: the checkpoint's)
distance: null   # camera mode: working distance in metres (default: median valid depth)
