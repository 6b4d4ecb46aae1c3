"""Pixel-wise angle accuracy of saved weights on the validation split: the fraction of graspable
pixels (GG-CNN band) whose read angle is within 30 degrees of the labelled one (chance: 1/3);
raw, after the decoder's smoothing, and by argmax.

Usage: python studies/ggt_lag/angle_probe.py '{"ggt": true}' weights.pt"""
import math, sys, json, torch
from datamodules.planar import PlanarGraspDataModule
from zoo.planar import GaussianGCNN
from zoo.planar.decode import angle_from_bins, bin_centres, gaussian_blur
from zoo.planar.targets import ggcnn_targets
from zoo.geometry.rectangles import angle_difference
torch.set_num_threads(1)
over = json.loads(sys.argv[1]); path = sys.argv[2]
cfg = dict(dcn=False, glff=False, scales=1); cfg.update(over)
m = GaussianGCNN(**cfg); m.load_state_dict(torch.load(path)); m.eval()
dm = PlanarGraspDataModule(image_size=96, n_train=400, n_val=100, n_test=8, batch_size=8, num_workers=0, seed=0)
dm.setup("fit")
tot = {"n": 0, "ok_raw": 0, "ok_smooth": 0, "ok_argmax": 0}
with torch.no_grad():
    for split, loader in (("val", dm.val_dataloader()),):
        for b in loader:
            out = m(b["image"]); g = b["grasps"]
            t = ggcnn_targets(g, b["image"].shape[-2:])
            ta = 0.5 * torch.atan2(t["sin"], t["cos"])[:, 0]
            mask = t["quality"][:, 0] > 0.5
            if m.hp.ggt:
                raw = angle_from_bins(out["angle"], "soft", 2)
                sm = angle_from_bins(gaussian_blur(out["angle"], 2.0), "soft", 2)
                am = angle_from_bins(gaussian_blur(out["angle"], 2.0), "argmax")
            else:
                raw = 0.5 * torch.atan2(out["sin"], out["cos"])[:, 0]
                sm = 0.5 * torch.atan2(gaussian_blur(out["sin"], 2.0), gaussian_blur(out["cos"], 2.0))[:, 0]
                am = sm
            for k, a in (("ok_raw", raw), ("ok_smooth", sm), ("ok_argmax", am)):
                tot[k] += int((angle_difference(a, ta)[mask] < math.radians(30)).sum())
            tot["n"] += int(mask.sum())
print(json.dumps({"over": over, **{k: round(v / tot["n"], 3) for k, v in tot.items() if k != "n"}}))
