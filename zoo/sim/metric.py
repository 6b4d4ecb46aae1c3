"""Simulated grasp success as a number for studies and test steps.

:func:`simulated_success` runs the ``zoo simulate`` protocol in-process on a planar model and
returns its rates: the top-1 success per pose first (the best-ranked grasp executed once per pose), the
objects lifted within the tries, the total success. :class:`SimulatedSuccessCallback` logs them from a Lightning fit, which
is how a sweep uses them without any change to :mod:`zoo.sweep` (its objective is a logged
metric): add the callback to the trials' base overrides and name its metric::

    # sweeps/my_study.yaml
    base:
      - +callbacks.sim._target_=zoo.sim.metric.SimulatedSuccessCallback
      - "+callbacks.sim.objects=[cube,jenga,mug,synthetic/box/0]"
      - +callbacks.sim.attempts=2
    metric: sim/top1_success       # or sim/object_success, sim/grasp_success (total success)
    direction: maximize

Each evaluation costs about one second per attempt on a CPU core (``benchmarks/sim_speed.py``),
so keep the object list short or raise ``every_n_epochs``. In plain Python::

    from zoo.sim.metric import simulated_success
    simulated_success(zoo.load(ckpt), ["cube", "mug"], attempts=3, seed=0)["top1_success"]
"""
from __future__ import annotations

from typing import Sequence

from zoo.errors import ConfigError
from zoo.sim.execute import run_protocol
from zoo.sim.world import SimCamera

__all__ = ["simulated_success", "SimulatedSuccessCallback", "default_camera"]


def default_camera():
    """The synthetic generator's default camera at 300 x 300 px (0.65 m up, 0.45 m of table across)."""
    return SimCamera.from_fov((300, 300), 0.65, 0.45)


def simulated_success(model, objects: Sequence[str], attempts: int = 3, seed: int = 0, grasps_per_object: int = 1,
                      camera=None, **kwargs) -> dict:
    """Grasp and object success of ``model`` (anything with ``predict_grasps(depth, rgb=, n=)``).

    Args:
        model: a planar zoo model (or any object with that method).
        objects: object names (see :func:`zoo.sim.world.resolve_object`).
        attempts: seeded poses per object.
        seed: the pose seed; same seed, same result.
        grasps_per_object: ranked grasps executed per pose (1 by default: in a study the
            model's best grasp is what counts, and it keeps the cost at one execution per pose).
        camera: a :class:`~zoo.sim.world.SimCamera` (:func:`default_camera` if None).
        **kwargs: ``params``, ``gripper_params``, ``physics`` of :func:`~zoo.sim.execute.run_protocol`.

    Returns:
        ``{"top1_success", "no_grasp_rate", "grasp_success" (total success), "object_success", "attempts",
        "successes", "objects_grasped", "per_object": {name: grasp success}, "result": the full run_protocol
        dict}`` (``top1_success`` is None with ``params.stop_on_success``).
    """
    mode = getattr(getattr(model, "hparams", None), "input_mode", "depth")
    n = int(grasps_per_object)

    def predict(depth, rgb):
        return model.predict_grasps(depth if mode != "rgb" else None, rgb=rgb if mode != "depth" else None, n=n)

    res = run_protocol(predict, list(objects), camera or default_camera(), attempts=attempts, grasps_per_object=n,
                       seed=seed, **kwargs)
    ov = res["overall"]
    return {"top1_success": ov["top1_success"], "no_grasp_rate": ov["no_grasp_rate"], "grasp_success": ov["grasp_success"], "object_success": ov["object_success"], "attempts": ov["attempts"],
            "successes": ov["successes"], "objects_grasped": ov["objects_grasped"],
            "per_object": {k: v["grasp_success"] for k, v in res["per_object"].items()}, "result": res}


try:  # the callback needs Lightning (a core dependency) but not PyBullet until it runs
    from lightning.pytorch.callbacks import Callback as _Callback
except ImportError:  # pragma: no cover
    _Callback = object


class SimulatedSuccessCallback(_Callback):
    """Log ``{prefix}top1_success`` (when defined), ``{prefix}no_grasp_rate``, ``{prefix}grasp_success`` and
    ``{prefix}object_success`` at the end of validation epochs.

    Args:
        objects: object names; attempts, seed, grasps_per_object: as :func:`simulated_success`.
        every_n_epochs: evaluate every n-th epoch (1: every epoch, so that a pruner monitoring the
            metric sees it at each report).
        prefix: metric name prefix (``sim/``).
    """

    def __init__(self, objects: Sequence[str] = ("cube", "jenga", "mug", "synthetic/box/0"), attempts: int = 2,
                 seed: int = 0, grasps_per_object: int = 1, every_n_epochs: int = 1, prefix: str = "sim/"):
        if not objects:
            raise ConfigError("callbacks.sim.objects", "needs at least one object")
        if int(every_n_epochs) < 1:
            raise ConfigError("callbacks.sim.every_n_epochs", f"must be >= 1, got {every_n_epochs}")
        self.objects, self.attempts, self.seed = list(objects), int(attempts), int(seed)
        self.grasps_per_object, self.every_n_epochs, self.prefix = int(grasps_per_object), int(every_n_epochs), prefix
        self.last: dict | None = None

    @staticmethod
    def camera_for(trainer):
        """The training data's camera when the fit's DataModule is synthetic (same pixels per metre),
        else :func:`default_camera`."""
        dm = getattr(trainer, "datamodule", None)
        if dm is None or getattr(dm, "source", None) != "synthetic":
            return default_camera()
        gen = dict(getattr(dm, "generator_kwargs", None) or {})
        size = gen.get("size", int(getattr(dm, "image_size", 300)))
        hw = (int(size), int(size)) if isinstance(size, int) else (int(size[0]), int(size[1]))
        return SimCamera.from_fov(hw, float(gen.get("camera_height", 0.65)), float(gen.get("fov_metres", 0.45)))

    def on_validation_epoch_end(self, trainer, pl_module) -> None:
        if trainer.sanity_checking or (trainer.current_epoch + 1) % self.every_n_epochs:
            return
        res = simulated_success(pl_module, self.objects, self.attempts, self.seed, self.grasps_per_object,
                                camera=self.camera_for(trainer))
        self.last = res
        if res["top1_success"] is not None:
            pl_module.log(f"{self.prefix}top1_success", float(res["top1_success"]))
        pl_module.log(f"{self.prefix}no_grasp_rate", float(res["no_grasp_rate"]))
        pl_module.log(f"{self.prefix}grasp_success", float(res["grasp_success"]))
        pl_module.log(f"{self.prefix}object_success", float(res["object_success"]))
