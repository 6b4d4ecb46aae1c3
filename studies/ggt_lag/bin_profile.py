"""What the K-bin angle head of saved GGT weights outputs: mean bin output inside / outside the
bands, the label's mean, the Smooth-L1 angle loss inside / outside the bands against that of an
all-zero output, and the correlation across bins of output and label at graspable pixels.

Usage: python studies/ggt_lag/bin_profile.py weights.pt ['{"angle_init": "harmonic"}']"""
import json, math, sys, torch
from datamodules.planar import PlanarGraspDataModule
from zoo.planar import GaussianGCNN
torch.set_num_threads(1)
over = json.loads(sys.argv[2]) if len(sys.argv) > 2 else {}
m = GaussianGCNN(**{"dcn": False, "glff": False, "scales": 1, "ggt": True, **over}); m.load_state_dict(torch.load(sys.argv[1])); m.eval()
dm = PlanarGraspDataModule(image_size=96, n_train=400, n_val=100, n_test=8, batch_size=8, num_workers=0, seed=0); dm.setup("fit")
F = torch.nn.functional
with torch.no_grad():
  for name, loader in (("train", dm.train_dataloader()), ("val", dm.val_dataloader())):
    acc = {k: 0.0 for k in ("out_in", "out_out", "lab_in", "loss_in", "loss_out", "zero_in", "corr", "n")}
    for i, b in enumerate(loader):
        if i >= 6: break
        o = m(b["image"]); t = m.encode_targets(b["grasps"], b["image"].shape[-2:])
        band = (t["quality"] > 0)[:, 0]
        a, la = o["angle"].permute(0, 2, 3, 1), t["angle"].permute(0, 2, 3, 1)
        l = F.smooth_l1_loss(a, la, reduction="none").sum(-1)
        ai, li = a[band], la[band]
        acc["out_in"] += ai.mean().item(); acc["out_out"] += a[~band].mean().item(); acc["lab_in"] += li.mean().item()
        acc["loss_in"] += l[band].sum().item() / l.numel(); acc["loss_out"] += l[~band].sum().item() / l.numel()
        acc["zero_in"] += (0.5 * li ** 2).sum().item() / l.numel()
        ac, lc = ai - ai.mean(1, keepdim=True), li - li.mean(1, keepdim=True)
        acc["corr"] += ((ac * lc).sum(1) / (ac.norm(dim=1) * lc.norm(dim=1) + 1e-9)).mean().item(); acc["n"] += 1
    print(name, {k: round(v / acc["n"], 4) for k, v in acc.items() if k != "n"})
