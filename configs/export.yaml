# `zoo export ckpt=PATH format=onnx|torchscript out=FILE`: a planar model's fast inference network
ckpt: ???
format: onnx      # onnx | torchscript
out: null         # output file; default <ckpt stem>.onnx / <ckpt stem>.torchscript.pt next to the checkpoint
opset: 19         # ONNX opset; >= 19 for deformable convolutions (ONNX DeformConv)
size: null        # side of the square example input used for tracing/checking; default the model's input size
check: true       # run the exported file once and compare its maps with the PyTorch model's
tolerance: 1.0e-4 # largest max-abs difference accepted by the check
