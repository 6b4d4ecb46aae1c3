"""The planar grasp LightningModule that every planar network plugs into.

A subclass supplies ``build_network()`` (a plain ``nn.Module`` mapping a normalised
``(B, C, H, W)`` image to dense maps) and, when its maps differ from GG-CNN's, overrides
``compute_loss`` and ``grasp_maps``. The module owns everything model-specific around the
network: input normalisation, target encoding from the raw rectangles of the batch, the loss,
decoding to rectangles, the rectangle-accuracy metrics and ``predict_grasps``.
"""
from __future__ import annotations

import math
from typing import Any, ClassVar

import lightning as L
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from zoo.metrics import rectangle_accuracy_collection
from zoo.optim import configure_optimizers as configure_optim
from zoo.planar.decode import decode_at_peaks, gaussian_blur, grasps_to_metric
from zoo.planar.fast import to_inference
from zoo.planar.hparams import PlanarHParams
from zoo.planar.preprocess import INPUT_CHANNELS, inpaint_depth, normalise_image
from zoo.planar.targets import ggcnn_targets

__all__ = ["PlanarGraspModule"]

VAL_IOUS = (0.25, 0.30, 0.35, 0.40, 0.45)
TEST_ANGLES = (30, 20, 15)


class PlanarGraspModule(L.LightningModule):
    """Base class of the planar zoo entries.

    The hyper-parameters are the class's ``hparams_class`` (:mod:`zoo.planar.hparams`: the
    top-level options and the groups ``targets``, ``decoding``, ``optim``, ...), given as keyword
    arguments: groups as mappings (``targets={"band": 0.5}``, as Hydra passes
    ``model.targets.band``) or as the flat names of earlier versions (``band=0.5``). The validated
    dataclass is ``self.hp``; ``self.hparams`` (what a checkpoint stores) holds the same as plain
    nested values.
    """

    zoo_name: ClassVar[str] = ""
    thread: ClassVar[str] = "planar"
    input_size: ClassVar[tuple[int, int]] = (300, 300)
    size_multiple: ClassVar[int] = 1
    hparams_class: ClassVar[type[PlanarHParams]] = PlanarHParams
    # options whose default changed: (group, field) -> the value checkpoints written before the
    # change were trained with (they store no value for it; see on_load_checkpoint)
    earlier_defaults: ClassVar[dict[tuple[str, str], Any]] = {}

    def __init__(self, **config: Any):
        super().__init__()
        self.hp = self.hparams_class.from_config(config, "model")
        # the checkpoint stores the validated values, plain and nested (floats as floats, lists):
        # load_from_checkpoint passes them back as keyword arguments, with no config and no pickles
        self.save_hyperparameters(self.hp.as_dict())
        self.input_channels = INPUT_CHANNELS[self.hp.input_mode]
        self.net = self.build_network()
        # the fast training path (zoo.planar.fast_train) of a network that has one
        if hasattr(self.net, "fast_train"):
            self.net.fast_train = self.hp.fast_train
        self.val_metrics = rectangle_accuracy_collection(VAL_IOUS, prefix="val/")
        self.test_metrics = rectangle_accuracy_collection(
            VAL_IOUS, angles=tuple(math.radians(a) for a in TEST_ANGLES), prefix="test/"
        )

    # -- to be provided by subclasses --------------------------------------------------------
    def build_network(self) -> nn.Module:
        raise NotImplementedError

    # -- network ------------------------------------------------------------------------------
    def forward(self, image: torch.Tensor) -> dict[str, torch.Tensor]:
        """Raw (un-normalised, metres) ``(B, C, H, W)`` image -> dict of ``(B, 1, H, W)`` maps."""
        x = normalise_image(image, self.hp.input_mode)
        return self.net(x)

    def encode_targets(self, grasps: torch.Tensor, size: tuple[int, int]) -> dict[str, torch.Tensor]:
        t = self.hp.targets
        return ggcnn_targets(grasps, size, max_width=t.max_width, band=t.band)

    def compute_loss(self, outputs: dict[str, torch.Tensor], grasps: torch.Tensor) -> dict[str, torch.Tensor]:
        """GG-CNN loss: the sum of the mean squared errors of the four maps."""
        targets = self.encode_targets(grasps, outputs["quality"].shape[-2:])
        parts = {k: F.mse_loss(outputs[k], targets[k]) for k in ("quality", "cos", "sin", "width")}
        parts["loss"] = sum(parts.values())
        return parts

    def grasp_maps(self, outputs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Network outputs -> smoothed ``(quality, angle [rad], width [px])``, each ``(B, H, W)``."""
        d = self.hp.decoding
        q = gaussian_blur(outputs["quality"], d.quality_sigma)[:, 0]
        cs = gaussian_blur(torch.cat([outputs["cos"], outputs["sin"]], 1), d.angle_sigma)
        angle = 0.5 * torch.atan2(cs[:, 1], cs[:, 0])
        width = gaussian_blur(outputs["width"], d.width_sigma)[:, 0] * self.hp.targets.max_width
        return q, angle, width

    def decode(self, outputs: dict[str, torch.Tensor], n: int = 1) -> torch.Tensor:
        """Outputs -> ``(B, n, 6)`` rectangles ``(cx, cy, angle, width, jaw, quality)``, NaN where none.

        The peaks of the smoothed quality map of :meth:`grasp_maps`, with the angle and width that
        :meth:`grasp_maps` gives there, smoothed around the peaks only
        (:func:`~zoo.planar.decode.decode_at_peaks`).
        """
        d = self.hp.decoding
        return decode_at_peaks(outputs["quality"], torch.cat([outputs["cos"], outputs["sin"]], 1), outputs["width"],
                               n=n, window=d.nms_window, threshold=d.quality_threshold, jaw_ratio=d.jaw_ratio,
                               quality_sigma=d.quality_sigma, angle_sigma=d.angle_sigma,
                               width_sigma=d.width_sigma, max_width=self.hp.targets.max_width)

    # -- Lightning hooks ------------------------------------------------------------------------
    def _check_batch(self, image: torch.Tensor) -> None:
        if image.shape[1] != self.input_channels:
            raise ValueError(
                f"model {self.zoo_name or type(self).__name__} was built for input_mode="
                f"{self.hp.input_mode!r} ({self.input_channels} channels) but the data yields "
                f"{image.shape[1]} channels; set model.input_mode to match data.input"
            )

    def _shared_step(self, batch: dict, stage: str) -> tuple[dict, dict]:
        image = batch["image"]
        self._check_batch(image)
        outputs = self(image)
        losses = self.compute_loss(outputs, batch["grasps"])
        bs = image.shape[0]
        self.log(f"{stage}/loss", losses["loss"], prog_bar=True, batch_size=bs, sync_dist=stage != "train")
        for k, v in losses.items():
            if k != "loss":
                self.log(f"{stage}/loss_{k}", v, batch_size=bs, sync_dist=stage != "train")
        return outputs, losses

    def statistics_step(self, batch: dict) -> None:
        """One forward pass of a training batch, for :class:`zoo.callbacks.PreciseBN`."""
        self(batch["image"])

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        _, losses = self._shared_step(batch, "train")
        return losses["loss"]

    def _eval_step(self, batch: dict, stage: str, metrics) -> dict:
        outputs, _ = self._shared_step(batch, stage)
        top = self.decode(outputs, n=1)
        metrics.update(top[:, 0, :5], batch["grasps"])
        bs = batch["image"].shape[0]
        self.log_dict(metrics, batch_size=bs)
        self.log(f"{stage}/acc", metrics["acc_iou25"], prog_bar=True, batch_size=bs)
        return {"grasps": top.detach()}

    def validation_step(self, batch: dict, batch_idx: int) -> dict:
        """Logs loss and rectangle accuracy; returns ``{"grasps": (B, 1, 6)}`` (top-1, network-input pixels)."""
        return self._eval_step(batch, "val", self.val_metrics)

    def test_step(self, batch: dict, batch_idx: int) -> dict:
        """As :meth:`validation_step`, at IoU 0.25-0.45 x angle 30/20/15 degrees; callbacks get the grasps."""
        return self._eval_step(batch, "test", self.test_metrics)

    def configure_optimizers(self):
        # the fast training path also takes the optimiser's fused kernel (one pass over all parameters
        # instead of a loop of small tensor operations per parameter; the same update to rounding)
        fused = bool(self.hp.fast_train) and all(p.is_floating_point() for p in self.parameters())
        return configure_optim(self, self.hp.optim, fused=fused or None)

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        """A checkpoint that stores no value for an option whose default has since changed
        (:attr:`earlier_defaults`) gets the value it was trained with back."""
        stored = checkpoint.get("hyper_parameters") or {}
        flat = {v: k for k, v in self.hparams_class.flat_names().items()}
        restore: dict[str, dict] = {}
        for (group, name), value in self.earlier_defaults.items():
            grouped = stored.get(group)
            if not (isinstance(grouped, dict) and name in grouped) and flat.get((group, name), name) not in stored:
                restore.setdefault(group, {})[name] = value
        if restore:
            values = self.hp.as_dict()
            for group, fields in restore.items():
                values[group].update(fields)
            self.hp = self.hparams_class.from_config(values, "model")
            self.hparams.update(self.hp.as_dict())

    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint["zoo_model"] = self.zoo_name
        # the training images' metres per pixel at the working distance, where the data knows it
        trainer = getattr(self, "_trainer", None)
        pixel_size = getattr(getattr(trainer, "datamodule", None), "pixel_size", None)
        if pixel_size:
            checkpoint["zoo_pixel_size"] = float(pixel_size)

    # -- inference ------------------------------------------------------------------------------
    def image_tensor(self, depth: np.ndarray | None, rgb: np.ndarray | None = None) -> torch.Tensor:
        """Numpy depth (H, W) metres and/or RGB (H, W, 3) -> ``(1, C, H, W)`` float tensor for this model."""
        mode = self.hp.input_mode
        chans = []
        shape = None
        if mode in ("depth", "rgbd"):
            if depth is None:
                raise ValueError(f"input_mode {mode!r} needs a depth image")
            d = np.asarray(depth, dtype=np.float32)
            d = d[..., 0] if d.ndim == 3 and d.shape[-1] == 1 else d
            if d.ndim != 2 or d.size == 0:
                raise ValueError(f"depth must be a non-empty (H, W) array, got shape {d.shape}")
            chans.append(inpaint_depth(d)[None])
            shape = d.shape
        if mode in ("rgb", "rgbd"):
            if rgb is None:
                raise ValueError(f"input_mode {mode!r} needs an RGB image")
            c = np.asarray(rgb)
            if c.ndim != 3 or c.shape[-1] != 3 or (shape is not None and c.shape[:2] != shape):
                raise ValueError(f"rgb must be (H, W, 3) matching the depth image, got shape {c.shape}")
            c = c.astype(np.float32) / (255.0 if c.dtype == np.uint8 else 1.0)
            chans.append(np.transpose(c, (2, 0, 1)))
        return torch.from_numpy(np.concatenate(chans, 0)[None])

    def to_inference(self) -> nn.Module:
        """The fast inference network (:func:`~zoo.planar.fast.to_inference`): raw ``(B, C, H, W)``
        image -> full-resolution maps, equal to ``self(image)``'s to float rounding; a separate
        module (this model, its training path and its parameters are untouched). The network
        supplies its fast body (its ``fast_body()`` method); ``NotImplementedError`` if it has none."""
        return to_inference(self)

    # Whether predict_grasps uses to_inference() (in eval mode); False runs the training network.
    # A network without a fast body needs False: with True, inference_maps raises (no silent fallback).
    fast_inference: bool = True

    def _weights_key(self) -> tuple:
        # the network's tensors only: to_inference() reads nothing else (walking the metric
        # collections' modules as well cost 0.15 ms per call)
        return tuple((t.data_ptr(), t._version, t.dtype) for t in (*self.net.parameters(), *self.net.buffers()))

    def inference_maps(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Full-resolution maps of a raw, size-padded ``(B, C, H, W)`` batch for decoding.

        In eval mode with ``fast_inference`` (the default) through the cached
        :meth:`to_inference` network, rebuilt whenever a parameter or buffer changes (in-place
        optimiser steps, ``load_state_dict``, moves between devices); otherwise ``self(x)``. A
        network without a fast body raises ``NotImplementedError`` here unless the class sets
        ``fast_inference = False``.
        """
        if self.training or not self.fast_inference:
            return self(x)
        key = self._weights_key()
        cached = self.__dict__.get("_fast_cache")
        if cached is None or cached[0] != key:
            self.__dict__["_fast_cache"] = cached = (key, self.to_inference())
        return cached[1](x)

    @staticmethod
    def _as_list(images, what: str) -> tuple[list, bool]:
        """One image or a batch -> ``(list, batched)``. A batch is a list / tuple, or a stacked
        array: ``(B, H, W)`` or ``(B, H, W, 1)`` depth (an ``(H, W, 1)`` array is one image),
        ``(B, H, W, 3)`` RGB."""
        if images is None:
            return [None], False
        if isinstance(images, (list, tuple)):
            return list(images), True
        a = np.asarray(images)
        if what == "depth":
            batched = a.ndim == 4 or (a.ndim == 3 and a.shape[-1] != 1)
        else:
            batched = a.ndim == 4
        return (list(a), True) if batched else ([a], False)

    @torch.inference_mode()
    def predict_grasps(self, depth, rgb=None, n: int = 5):
        """Best ``n`` grasps of one image, as ``(k, 6)`` rows ``(cx, cy, angle, width, jaw, quality)``.

        Rectangles are in the input image's pixels; ``k <= n`` (peaks below the quality threshold
        are not returned). ``quality`` is the smoothed quality map at the grasp's centre: the
        network's regression of its training target (1 on a grasp's centre line, falling to 0 off
        it), unclipped, so a ranking score that may exceed 1 (or, rarely, be below 0), not a
        probability. Missing depth (0 or NaN) is inpainted first. Any image size works: the
        image is padded to the network's size multiple and the maps cropped back.

        Batched: a list (or ``(B, H, W)`` stack) of depth images (and/or of RGB images) gives a
        list of ``(k_i, 6)`` arrays, one per image, from one forward pass and one decoding per
        group of equally sized images (each image's result equals its single-image call's).
        In eval mode the fast inference network is used (:meth:`inference_maps`).
        """
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        mode = self.hp.input_mode
        depths, batched_d = self._as_list(depth if mode != "rgb" else None, "depth")
        rgbs, batched_c = self._as_list(rgb if mode != "depth" else None, "rgb")
        batched = batched_d or batched_c
        count = max(len(depths), len(rgbs))
        if len(depths) == 1 and count > 1 and not batched_d:
            depths = depths * count
        if len(rgbs) == 1 and count > 1 and not batched_c:
            rgbs = rgbs * count
        if len(depths) != len(rgbs):
            raise ValueError(f"got {len(depths)} depth and {len(rgbs)} RGB images; give one of each per scene")
        if count == 0:
            return []
        was_training = self.training
        if was_training:         # eval() walks every submodule, the metric collections too (0.7 ms a call)
            self.eval()
        try:
            tensors = [self.image_tensor(d, c) for d, c in zip(depths, rgbs)]
            groups: dict[tuple, list[int]] = {}
            for i, t in enumerate(tensors):
                groups.setdefault(tuple(t.shape[-2:]), []).append(i)
            results: list = [None] * len(tensors)
            for (h, w), members in groups.items():
                x = torch.cat([tensors[i] for i in members]).to(self.device)
                m = self.size_multiple
                ph, pw = (-h) % m, (-w) % m
                if ph or pw:
                    x = F.pad(x, (0, pw, 0, ph), mode="replicate")
                outputs = self.inference_maps(x)
                outputs = {k: v[..., :h, :w] if v.shape[-2:] == x.shape[-2:] else
                           F.interpolate(v, size=x.shape[-2:], mode="bilinear", align_corners=False)[..., :h, :w]
                           for k, v in outputs.items()}
                rows = self.decode(outputs, n=n).cpu().numpy()
                for j, i in enumerate(members):
                    results[i] = rows[j][np.isfinite(rows[j]).all(1)]
        finally:
            if was_training:
                self.train()
        return results if batched else results[0]

    @torch.inference_mode()
    def predict_maps(self, depth, rgb=None) -> dict[str, np.ndarray]:
        """The maps :meth:`predict_grasps` decodes, of one image: ``quality`` (smoothed, the score of
        a grasp centred there), ``angle`` (radians) and ``width`` (pixels), each ``(H, W)`` float32 in
        the input image's pixels (:meth:`grasp_maps`)."""
        mode = self.hp.input_mode
        was_training = self.training
        if was_training:
            self.eval()
        try:
            x = self.image_tensor(depth if mode != "rgb" else None, rgb if mode != "depth" else None).to(self.device)
            h, w = x.shape[-2:]
            m = self.size_multiple
            if (-h) % m or (-w) % m:
                x = F.pad(x, (0, (-w) % m, 0, (-h) % m), mode="replicate")
            outputs = {k: v if v.shape[-2:] == x.shape[-2:] else
                       F.interpolate(v, size=x.shape[-2:], mode="bilinear", align_corners=False)
                       for k, v in self.inference_maps(x).items()}
            maps = self.grasp_maps(outputs)
        finally:
            if was_training:
                self.train()
        return {k: v[0, :h, :w].float().cpu().numpy() for k, v in zip(("quality", "angle", "width"), maps)}

    def predict_grasps_metric(self, depth: np.ndarray, camera, rgb: np.ndarray | None = None, n: int = 5) -> np.ndarray:
        """:meth:`predict_grasps` in metres: ``(k, 7)`` rows ``(x, y, z, angle, width_m, jaw_m, quality)``.

        ``camera`` holds the pinhole intrinsics ``fx, fy, cx, cy`` (pixels) as attributes (e.g. the
        synthetic generator's :class:`~datamodules.planar.synthetic.Camera`) or keys; ``depth`` is
        the z-depth in metres. See :func:`~zoo.planar.decode.grasps_to_metric`.
        """
        get = camera.get if isinstance(camera, dict) else (lambda k: getattr(camera, k))
        try:
            fx, fy, cx, cy = (float(get(k)) for k in ("fx", "fy", "cx", "cy"))
        except (AttributeError, TypeError, ValueError):
            raise ValueError(f"camera must give fx, fy, cx, cy (pixels), got {camera!r}") from None
        rows = self.predict_grasps(depth, rgb=rgb, n=n)
        return grasps_to_metric(rows, depth, fx, fy, cx, cy)
