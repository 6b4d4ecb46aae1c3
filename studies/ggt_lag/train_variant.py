"""One short controlled Gaussian-GCNN run (96-px synthetic scenes, 400 train / 100 val, batch 8,
seed 0, dcn/glff off, one output scale), then the validation split's accuracy at IoU 0.25, its
miss breakdown (zoo.planar.diagnostics) and the validation losses, as one JSON line.

Usage: python studies/ggt_lag/train_variant.py '{"ggt": true}' EPOCHS [IMAGE_SIZE]
(env SAVE=path.pt keeps the weights for the probes; env SEED=n sets the training seed, 0 by
default: initialisation, batch order, augmentation; the scenes stay those of data seed 0)."""
import json, math, os, sys, time, warnings
import torch, lightning as L
warnings.filterwarnings("ignore")
from datamodules.planar import PlanarGraspDataModule
from zoo.planar import GaussianGCNN
from zoo.planar.decode import gaussian_blur
from zoo.planar.diagnostics import miss_breakdown
from zoo.geometry.iou import rect_match_batch
over = json.loads(sys.argv[1]); epochs = int(sys.argv[2]) if len(sys.argv) > 2 else 2
size = int(sys.argv[3]) if len(sys.argv) > 3 else 96
torch.set_num_threads(1)
L.seed_everything(int(os.environ.get("SEED", 0)), verbose=False)
dm = PlanarGraspDataModule(image_size=size, n_train=400, n_val=100, n_test=8, batch_size=8, num_workers=0, seed=0)
cfg = dict(dcn=False, glff=False, scales=1); cfg.update(over)
model = GaussianGCNN(**cfg)
t0 = time.time()
tr = L.Trainer(max_epochs=epochs, logger=False, enable_checkpointing=False, enable_progress_bar=False,
               enable_model_summary=False, num_sanity_val_steps=0, accelerator="cpu", devices=1)
tr.fit(model, dm)

if os.environ.get("SAVE"): torch.save(model.state_dict(), os.environ["SAVE"])
model.eval(); preds, gts, peaks, parts = [], [], [], {}
with torch.no_grad():
    for b in dm.val_dataloader():
        out = model(b["image"])
        for k, v in model.compute_loss(out, b["grasps"]).items():
            parts[k] = parts.get(k, 0) + float(v) / len(dm.val_dataloader())
        preds.append(model.decode(out, n=1)[:, 0, :5]); gts.append(b["grasps"])
        peaks.append(gaussian_blur(out["quality"], model.hp.decoding.quality_sigma).amax((1, 2, 3)))
p = torch.cat(preds); g = torch.cat([torch.nn.functional.pad(x, (0, 0, 0, 40 - x.shape[1]), value=math.nan) for x in gts])
pk = torch.cat(peaks)
acc = rect_match_batch(p, g).double().mean().item()
print(json.dumps({"over": over, "epochs": epochs, "acc25": round(acc, 3), "breakdown": miss_breakdown(p, g),
                  "peak_smoothed_median": round(pk.median().item(), 3), "peak_min": round(pk.min().item(), 3),
                  "val_loss": {k: round(v, 5) for k, v in parts.items()}, "s": round(time.time() - t0)}))
