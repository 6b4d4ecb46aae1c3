"""Decode-only variants (model.decoding.*) of saved weights on the validation split: accuracy and
miss breakdown per variant, no retraining.

Usage: python studies/ggt_lag/decode_variants.py '{"ggt": true}' weights.pt '[{}, {"quality_threshold": 0.1}]'"""
import json, math, sys, torch
from datamodules.planar import PlanarGraspDataModule
from zoo.planar import GaussianGCNN
from zoo.planar.diagnostics import miss_breakdown
from zoo.geometry.iou import rect_match_batch
torch.set_num_threads(1)
over = json.loads(sys.argv[1]); path = sys.argv[2]; variants = json.loads(sys.argv[3])
dm = PlanarGraspDataModule(image_size=96, n_train=400, n_val=100, n_test=8, batch_size=8, num_workers=0, seed=0)
dm.setup("fit")
cfg = dict(dcn=False, glff=False, scales=1); cfg.update(over)
base = GaussianGCNN(**cfg); base.load_state_dict(torch.load(path)); base.eval()
outs, gts = [], []
with torch.no_grad():
    for b in dm.val_dataloader():
        outs.append(base(b["image"])); gts.append(b["grasps"])
for v in variants:
    m = GaussianGCNN(**{**cfg, "decoding": v}); m.load_state_dict(base.state_dict()); m.eval()
    p = torch.cat([m.decode(o, n=1)[:, 0, :5] for o in outs])
    g = torch.cat([torch.nn.functional.pad(x, (0, 0, 0, 40 - x.shape[1]), value=math.nan) for x in gts])
    print(json.dumps({"decoding": v, "acc25": round(rect_match_batch(p, g).double().mean().item(), 3), "breakdown": miss_breakdown(p, g)}))
