"""The planar models' hyper-parameters, grouped by what they govern; every default lives here.

=============  ==========================================================================  ==========
group          options                                                                     models
=============  ==========================================================================  ==========
(top level)    ``input_mode``, ``fast_train``; the network: ``channels``, ``dropout``;      all
               Gaussian-GCNN's ``dcn``, ``glff``, ``ggt``, ``scales``, ``angle_bins``,
               ``angle_init``
``targets``    target encoding: ``max_width``, ``band``; ``sigma_q``, ``sigma_a``,          all
               ``sigma_jaw``, ``angle_overlap`` (GGT)
``loss``       ``scale_weights``, ``head_weights``; ``angle_loss``, ``angle_reduction``,    Gaussian-GCNN
               ``angle_pixels``, ``positive_weight``
``decoding``   maps -> rectangles: ``quality_sigma``, ``angle_sigma``, ``width_sigma``,     all
               ``nms_window``, ``quality_threshold``, ``jaw_ratio``; ``angle_readout``
``optim``      ``optimizer`` (Adam), ``lr``, ``weight_decay``, ``scheduler``,               all
               ``min_lr_ratio`` (:class:`zoo.optim.Optim`)
=============  ==========================================================================  ==========

``configs/model/<name>.yaml`` holds the same keys nested the same way (``model.targets.sigma_q``).
The flat names of earlier versions (``model.sigma_q``) are still accepted and put into their group
(:meth:`zoo.hparams.HParams.from_config`).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from zoo.errors import check
from zoo.hparams import HParams, check_positive
from zoo.optim import Optim as BaseOptim

__all__ = ["INPUT_MODES", "Targets", "GaussianTargets", "GaussianLoss", "Decoding", "GaussianDecoding", "Optim",
           "PlanarHParams", "GRConvNetHParams", "GaussianGCNNHParams"]

INPUT_MODES = ("depth", "rgb", "rgbd")
ANGLE_REDUCTIONS = ("sum", "mean", "energy")
ANGLE_PIXELS = ("all", "graspable")
ANGLE_LOSSES = ("smooth_l1", "softmax_ce")
ANGLE_INITS = ("random", "harmonic")


@dataclass(frozen=True)
class Targets(HParams):
    """Target encoding: how each rectangle becomes the maps the network is trained on.

    ``max_width``: gripper opening in pixels that the width map's 1.0 stands for (decoding
    multiplies back by it); ``band``: fraction of each rectangle's opening labelled graspable
    (1/3 in GG-CNN).
    """

    max_width: float = 150.0
    band: float = 1.0 / 3.0

    def check(self, prefix: str) -> None:
        check(self.max_width > 0, f"{prefix}.max_width", f"must be > 0 pixels, got {self.max_width}")
        check(0 < self.band <= 1, f"{prefix}.band", f"must be in (0, 1], got {self.band}")


@dataclass(frozen=True)
class GaussianTargets(Targets):
    """:class:`Targets` and the Gaussian-guided ones (``ggt``; :func:`~zoo.planar.targets.ggt_targets`).

    ``sigma_q``: σ of the quality Gaussian across the centre line, as a fraction of each
    rectangle's opening. The paper leaves it open; the default 1/3 is the best of 1/24, 1/12,
    1/6, 1/3 on validation data (``sweeps/gaussian_sigma_seeds.yaml``, the +GGT row, seeds 0-2,
    ``experiment=study_cpu``: mean best validation accuracy at IoU 0.25 0.855 for 1/3, 0.851 for
    1/6, 0.823 for 1/12; ``studies/gaussian_sigma/``). Checkpoints written while it was 1/12 load
    with 1/12. ``sigma_a``: σ of the angle label, in bins; ``sigma_jaw``: σ of the
    shallow decay along the jaw, as a multiple of the jaw size (``inf`` = none);
    ``angle_overlap``: where bands overlap, the angle label of the best-quality rectangle
    (``best``, default) or the bin-wise maximum of every rectangle's label there (``max``).

    The paper does not say how overlapping rectangles are labelled. In the synthetic scenes 57%
    of graspable pixels lie in two or more bands and 29% in bands at least 30° apart; with
    ``best`` their label is the angle of whichever centre line is nearest, which changes from
    pixel to pixel; ``max`` labels every valid angle, which K bins can hold and ``cos``/``sin``
    cannot. On the validation split: 0.47 against 0.44 after 100 steps, and with
    ``loss.angle_loss=softmax_ce`` 0.57 against 0.55 after 200 steps. The default is ``max``
    (chosen on validation data with :class:`GaussianLoss`'s ``softmax_ce``; checkpoints written
    before it was the default were trained with ``best`` and load with it).
    """

    sigma_q: float = 1.0 / 3.0
    sigma_a: float = 1.0
    sigma_jaw: float = 1.0
    angle_overlap: str = "max"

    def check(self, prefix: str) -> None:
        super().check(prefix)
        check(self.angle_overlap in ("best", "max"), f"{prefix}.angle_overlap",
              f"must be 'best' or 'max', got {self.angle_overlap!r}")
        for key in ("sigma_q", "sigma_a", "sigma_jaw"):
            check_positive(getattr(self, key), f"{prefix}.{key}")


@dataclass(frozen=True)
class GaussianLoss(HParams):
    """Loss weights of the full, 1/2 and 1/4 scales (the first ``scales`` used) and of the
    quality, angle and width heads, and how the K-bin angle loss of ``ggt`` is formed.

    Li et al. (2022) label the angle with K circular Gaussian bins; this implementation reads the
    paper as training every head by Smooth-L1 regression on its label, which leaves open how the
    K angle-bin terms are combined, whether pixels outside the graspable band count, and how
    positive pixels are weighted. Each is an option here. That plain reading (``smooth_l1``,
    ``all``, with ``targets.angle_overlap=best``) learns the angle far more slowly than GG-CNN's
    ``cos``/``sin``; the defaults are the cross-entropy below (``softmax_ce``, ``graspable``,
    ``angle_overlap=max``), chosen on validation data only: ``studies/ggt_lag/README.md`` has the
    runs (96-px scenes, 400 training / 100 validation, seeds 0 and 1) behind the notes below, and
    on the hard preset (800 / 200 scenes, seed 0) it reached 0.715 after 700 steps against 0.595
    for GG-CNN targets on the same net. Checkpoints written before these were the defaults store
    no value for them and load with the plain reading they were trained with.

    - ``angle_loss``: ``smooth_l1`` (regress the bin labels) or ``softmax_ce`` (default)
      (cross-entropy of the bins' softmax against the label normalised to sum 1; the readout then
      takes the softmax). Regressed bins first learn the labels' part common to all bins (where
      a grasp is) and after 200 steps still barely say which angle; the cross-entropy is
      invariant to that common part, so all of its gradient is about the angle. After 200 steps:
      0.55 at IoU 0.25 against 0.42 (GG-CNN targets 0.63); with ``targets.angle_overlap=max``
      0.57, and 0.57 against 0.26 with a second training seed (GG-CNN targets 0.55); after 100
      steps no better (0.41 / 0.44). It is a loss on graspable pixels by construction (the label is 0 elsewhere).
    - ``angle_reduction``: the K bins' terms ``sum`` (default), ``mean`` (sum / K) or ``energy``
      (sum / the label's squared norm ``≈ sqrt(pi) sigma_a``, so that an all-zero output costs as
      much per graspable pixel as GG-CNN's ``cos``/``sin``). The sum is ~85% of the loss, yet
      under Adam the balance barely mattered: 0.44 / 0.41 / 0.37 after 100 steps (±0.05); with
      ``softmax_ce`` ``mean`` traded angle misses for width misses at the same 0.55.
    - ``angle_pixels``: ``all`` (outside the bands every bin's label is 0) or ``graspable``
      (default; only pixels inside a band count): with ``smooth_l1`` 0.38 against 0.44 after 100
      steps; with ``softmax_ce`` the same loss either way (its label is 0 outside the bands).
    - ``positive_weight``: weight of the quality loss on graspable pixels (target > 0), others 1,
      against the Gaussian label's few high pixels. Default 1 (unweighted); raising the whole
      quality weight instead (``head_weights=[4, 1, 1]``) gave 0.30.
    """

    scale_weights: tuple[float, ...] = (1.0, 0.5, 0.25)
    head_weights: tuple[float, ...] = (1.0, 1.0, 1.0)
    angle_loss: str = "softmax_ce"
    angle_reduction: str = "sum"
    angle_pixels: str = "graspable"
    positive_weight: float = 1.0

    def check(self, prefix: str) -> None:
        hw = list(self.head_weights)
        check(len(hw) == 3 and all(v >= 0 for v in hw) and sum(hw) > 0,
              f"{prefix}.head_weights", f"needs 3 weights >= 0 (quality, angle, width) not all 0, got {hw}")
        check(self.angle_reduction in ANGLE_REDUCTIONS, f"{prefix}.angle_reduction",
              f"must be one of {list(ANGLE_REDUCTIONS)}, got {self.angle_reduction!r}")
        check(self.angle_loss in ANGLE_LOSSES, f"{prefix}.angle_loss",
              f"must be one of {list(ANGLE_LOSSES)}, got {self.angle_loss!r}")
        check(self.angle_pixels in ANGLE_PIXELS, f"{prefix}.angle_pixels",
              f"must be one of {list(ANGLE_PIXELS)}, got {self.angle_pixels!r}")
        check(self.positive_weight > 0, f"{prefix}.positive_weight", f"must be > 0, got {self.positive_weight}")


@dataclass(frozen=True)
class Decoding(HParams):
    """Maps -> rectangles: Gaussian smoothing of the quality (2.0 in GG-CNN), angle and width
    (1.0 in GG-CNN) maps before reading them, the non-maximum suppression window (pixels), the
    minimum peak quality, and the decoded jaw as a fraction of the opening."""

    quality_sigma: float = 2.0
    angle_sigma: float = 2.0
    width_sigma: float = 1.0
    nms_window: int = 21
    quality_threshold: float = 0.2
    jaw_ratio: float = 0.5

    def check(self, prefix: str) -> None:
        for key in ("quality_sigma", "angle_sigma", "width_sigma"):
            val = getattr(self, key)
            check(val >= 0, f"{prefix}.{key}", f"must be >= 0, got {val}")
        check(self.nms_window >= 1, f"{prefix}.nms_window", f"must be >= 1 pixel, got {self.nms_window}")
        check(0 <= self.quality_threshold < 1, f"{prefix}.quality_threshold",
              f"must be in [0, 1), got {self.quality_threshold}")
        check(self.jaw_ratio > 0, f"{prefix}.jaw_ratio", f"must be > 0, got {self.jaw_ratio}")


@dataclass(frozen=True)
class GaussianDecoding(Decoding):
    """:class:`Decoding` and the angle readout of the angle bins (``ggt``): ``soft`` (circular
    soft-argmax around the best bin) or ``argmax``."""

    angle_readout: str = "soft"

    def check(self, prefix: str) -> None:
        super().check(prefix)
        check(self.angle_readout in ("soft", "argmax"), f"{prefix}.angle_readout",
              f"must be 'soft' or 'argmax', got {self.angle_readout!r}")


@dataclass(frozen=True)
class Optim(BaseOptim):
    """The planar defaults of :class:`zoo.optim.Optim`: Adam, no weight decay, ``scheduler``
    ``constant`` (as GG-CNN and GR-ConvNet train); ``cosine`` is what the fixed-budget studies use,
    so that each run ends on a plateau."""

    optimizer: str = "adam"
    weight_decay: float = 0.0
    scheduler: str = "constant"


@dataclass(frozen=True)
class PlanarHParams(HParams):
    """GG-CNN and GG-CNN2: ``input_mode`` ``depth`` (1 channel), ``rgb`` (3) or ``rgbd`` (4,
    depth first), and the groups.

    ``fast_train`` (every planar model): the network's forward pass runs the fast training path
    (:mod:`zoo.planar.fast_train`: transposed convolutions as phase convolutions, merged heads,
    channels-last, deformable convolutions by ``grid_sample``), the same function with the same
    gradients and the same parameters (checkpoints are unchanged either way); ``False`` runs the
    plain modules."""

    input_mode: str = "depth"
    fast_train: bool = True
    targets: Targets = field(default_factory=Targets)
    decoding: Decoding = field(default_factory=Decoding)
    optim: Optim = field(default_factory=Optim)

    def check(self, prefix: str) -> None:
        check(self.input_mode in INPUT_MODES, f"{prefix}.input_mode",
              f"must be one of {sorted(INPUT_MODES)}, got {self.input_mode!r}")


@dataclass(frozen=True)
class GRConvNetHParams(PlanarHParams):
    """GR-ConvNet: channel width ``C`` of the first layer (32 in the paper) and the dropout
    before the heads (0.1 in the paper's training)."""

    channels: int = 32
    dropout: float = 0.1

    def check(self, prefix: str) -> None:
        super().check(prefix)
        check(self.channels >= 1, f"{prefix}.channels", f"must be an int >= 1, got {self.channels!r}")
        check(0 <= self.dropout < 1, f"{prefix}.dropout", f"must be in [0, 1), got {self.dropout}")


@dataclass(frozen=True)
class GaussianGCNNHParams(PlanarHParams):
    """Gaussian-GCNN (defaults: the full model): the parts as flags, output ``scales`` (1 or 3),
    ``angle_bins`` K, stem width ``channels``, ``dropout`` before the heads; see
    :class:`~zoo.planar.gaussian_gcnn.GaussianGCNN`.

    ``angle_init`` (``ggt``): ``random`` (default: PyTorch's initialisation of the K-bin head;
    the paper names none) or ``harmonic`` (:func:`~zoo.planar.gaussian_gcnn.harmonic_init_`: the
    bins start as one smooth function of the angle, as a ``cos``/``sin`` head). ``harmonic`` did
    not make the angle learn faster on the validation split (39% of graspable pixels within 30°
    after 100 steps against 40%; top-1 0.37 against 0.44), so the default stays.
    """

    dcn: bool = True
    glff: bool = True
    ggt: bool = True
    scales: int = 3
    angle_bins: int = 18
    angle_init: str = "random"
    channels: int = 16
    dropout: float = 0.0
    targets: GaussianTargets = field(default_factory=GaussianTargets)
    loss: GaussianLoss = field(default_factory=GaussianLoss)
    decoding: GaussianDecoding = field(default_factory=GaussianDecoding)

    def check(self, prefix: str) -> None:
        super().check(prefix)
        check(self.scales in (1, 3), f"{prefix}.scales", f"must be 1 or 3, got {self.scales!r}")
        check(self.angle_bins >= 2, f"{prefix}.angle_bins", f"must be an int >= 2, got {self.angle_bins!r}")
        check(self.channels >= 1, f"{prefix}.channels", f"must be an int >= 1, got {self.channels!r}")
        check(0 <= self.dropout < 1, f"{prefix}.dropout", f"must be in [0, 1), got {self.dropout}")
        check(self.angle_init in ANGLE_INITS, f"{prefix}.angle_init",
              f"must be one of {list(ANGLE_INITS)}, got {self.angle_init!r}")
        sw = list(self.loss.scale_weights)
        check(len(sw) >= self.scales and all(v >= 0 for v in sw) and sum(sw[:self.scales]) > 0,
              f"{prefix}.loss.scale_weights",
              f"needs {self.scales} weights >= 0 (full, 1/2, 1/4) not all 0, got {sw}")
