"""No training: rectangle sizes of the study's scenes, a perfect net (outputs = targets) decoded,
the smoothed peak height of the quality label, positive-pixel fractions and the loss of an
all-zero output per head, at 96 and 192 px, GGT and GG-CNN targets.

Usage: python studies/ggt_lag/targets_analysis.py"""
import math, sys, torch
from datamodules.planar import PlanarGraspDataModule
from zoo.planar import GaussianGCNN
from zoo.planar.decode import gaussian_blur
from zoo.geometry.iou import rect_match_batch
torch.manual_seed(0)
for size in (96, 192):
    dm = PlanarGraspDataModule(image_size=size, n_train=8, n_val=100, n_test=8, batch_size=100, num_workers=0)
    dm.setup("fit")
    b = next(iter(dm.val_dataloader()))
    g = b["grasps"]
    v = torch.isfinite(g).all(-1)
    wid = g[..., 3][v]
    print(f"--- {size}px: rects/img {v.sum(1).float().mean():.1f}, opening px median {wid.median():.1f} "
          f"p10 {wid.quantile(.1):.1f} p90 {wid.quantile(.9):.1f}, jaw median {g[...,4][v].median():.1f}")
    for ggt in (True, False):
        m = GaussianGCNN(ggt=ggt, dcn=False, glff=False, scales=1).eval()
        t = m.encode_targets(g, (size, size))
        if not ggt:
            t["cos"], t["sin"] = t["cos"], t["sin"]
        out = dict(t)
        top = m.decode(out, n=1)
        hit = rect_match_batch(top[:, 0, :5], g)
        q = t["quality"]
        qs = gaussian_blur(q, m.hp.decoding.quality_sigma)
        peak_raw = q.amax((1, 2, 3)); peak_s = qs.amax((1, 2, 3))
        pos = q > 0
        print(f"ggt={ggt}: perfect-net acc {hit.float().mean():.3f}, none {torch.isnan(top[:,0,0]).sum().item()}, "
              f"peak after smoothing median {peak_s.median():.3f} min {peak_s.min():.3f}; "
              f"band pixels {pos.float().mean():.4f} of all, q>0.5 {(q>0.5).float().mean():.4f}, "
              f"mean q in band {q[pos].mean():.3f}, sum q / band px {q.sum()/pos.sum():.3f}")
        # loss magnitude of an all-zero net, per term
        z = {k: torch.zeros_like(x) for k, x in t.items()}
        F = torch.nn.functional
        lq = F.smooth_l1_loss(z["quality"], t["quality"])
        if ggt:
            la_sum = F.smooth_l1_loss(z["angle"], t["angle"], reduction="none").sum(1).mean()
            la_mean = F.smooth_l1_loss(z["angle"], t["angle"])
            print(f"   zero-net losses: quality {lq:.5f} angle(sum K) {la_sum:.5f} angle(mean K) {la_mean:.5f} "
                  f"width {F.smooth_l1_loss(z['width'], t['width']):.5f}")
            # angle label mass per band pixel
            am = t["angle"].sum(1)[pos[:, 0]]
            print(f"   angle label sum over K per band px {am.mean():.3f} (sq {(t['angle']**2).sum(1)[pos[:,0]].mean():.3f})")
        else:
            la = F.smooth_l1_loss(z["cos"], t["cos"]) + F.smooth_l1_loss(z["sin"], t["sin"])
            print(f"   zero-net losses: quality {lq:.5f} angle(cos+sin) {la:.5f} width {F.smooth_l1_loss(z['width'], t['width']):.5f}")
