"""``zoo simulate ckpt=PATH [objects=[...]] [attempts=3] [grasps_per_object=3] [seed=0] [images=true]``.

Composes ``configs/simulate.yaml`` with the overrides (``objects=[...]`` is applied after composing:
``configs/objects/`` is a config group of another thread), loads a planar checkpoint, runs
:func:`zoo.sim.execute.run_protocol` and writes to the run directory: ``simulate_config.yaml``,
``sim_results.json`` (summary, per object, per rank, every attempt, the camera used),
``sim_results.md`` (the table) and, with ``images=true``, ``images/<object>_t<trial>.png``.
Mistakes are one-line errors with exit status 2: a missing or foreign checkpoint, a model of
another thread, a missing URDF, PyBullet not installed, ``views=ortho`` without ``zoo.ortho``.
"""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path

from zoo.cli.common import UsageError, Verb, check_output_path, compose, load_checkpoint, new_run_dir, quiet_libraries, \
    split_args, write_run_config
from zoo.errors import ConfigError

__all__ = ["VERB", "run", "load_planar_model", "camera_from_config"]


def load_planar_model(path, device: str = "cpu"):
    """Load a zoo checkpoint and check that it is a planar grasp model; ``ConfigError("ckpt", ...)`` if not."""
    model = load_checkpoint(path, "planar", "simulate", device)
    if not callable(getattr(model, "predict_grasps", None)):
        raise ConfigError("ckpt", f"{path} holds a model without predict_grasps ({getattr(model, 'zoo_name', type(model).__name__)}); "
                                  "zoo simulate executes planar grasp models (predict_grasps on a depth image)")
    return model


def _training_camera(ckpt: Path) -> dict | None:
    """Camera of the synthetic data a checkpoint was trained on, from its run's ``config.yaml``."""
    cfg_path = ckpt.resolve().parent.parent / "config.yaml"
    if not cfg_path.is_file():
        return None
    from omegaconf import OmegaConf

    try:
        cfg = OmegaConf.load(cfg_path)
        data = cfg.get("data") or {}
    except Exception:
        return None
    if data.get("source") != "synthetic":
        return None
    gen = data.get("generator") or {}
    size = gen.get("size", data.get("image_size", 300))
    w = int(size[1]) if not isinstance(size, int) else int(size)
    height = float(gen.get("camera_height", 0.65))
    fov = float(gen.get("fov_metres", 0.45))
    return {"config": str(cfg_path), "image_width": w, "height": height, "fov_metres": fov, "f": w * height / fov}


def _recorded_pixel_size(ckpt: Path) -> float | None:
    """The training pixel size a checkpoint records (``zoo_pixel_size``), if any."""
    import torch

    try:
        value = torch.load(ckpt, map_location="cpu", weights_only=True).get("zoo_pixel_size")
    except Exception:
        return None
    return float(value) if value else None


def camera_from_config(cam_cfg, ckpt: Path | None = None):
    """``camera`` config (+ the checkpoint, with ``match_ckpt``) -> ``(SimCamera, note)``."""
    from zoo.sim.world import SimCamera

    size = list(cam_cfg.size) if not isinstance(cam_cfg.size, int) else [cam_cfg.size, cam_cfg.size]
    if len(size) != 2 or not all(int(s) >= 16 for s in size):
        raise ConfigError("camera.size", f"expected [H, W] with both >= 16 pixels, got {cam_cfg.size}")
    for key in ("height", "fov_metres"):
        if not float(cam_cfg[key]) > 0:
            raise ConfigError(f"camera.{key}", f"must be > 0, got {cam_cfg[key]}")
    if not 0 < float(cam_cfg.near) < float(cam_cfg.far):
        raise ConfigError("camera.near", f"need 0 < near < far, got near={cam_cfg.near}, far={cam_cfg.far}")
    h, w = int(size[0]), int(size[1])
    height, fov = float(cam_cfg.height), float(cam_cfg.fov_metres)
    note = f"camera: {w}x{h} px, {height} m above the table, {fov} m of table across (configured)"
    train = _training_camera(Path(ckpt)) if (ckpt is not None and cam_cfg.get("match_ckpt", True)) else None
    pixel_size = _recorded_pixel_size(Path(ckpt)) if (train is None and ckpt is not None and cam_cfg.get("match_ckpt", True)) else None
    if pixel_size is not None:   # e.g. an imported checkpoint: metres per pixel at the working distance
        fov = w * pixel_size
        note = (f"camera: {w}x{h} px, {height} m above the table, {pixel_size * 1000:.3g} mm per pixel at the table, "
                "the checkpoint's training pixel size")
    if train is not None:
        height = train["height"]
        fov = w * height / train["f"]
        note = (f"camera: {w}x{h} px, {height} m above the table, f = {train['f']:.1f} px, matching the training camera "
                f"({train['image_width']} px across {train['fov_metres']} m at {train['height']} m, from {train['config']})")
    cam = SimCamera.from_fov((h, w), height, fov, near=float(cam_cfg.near), far=float(cam_cfg.far))
    if cam.z >= cam.far:
        raise ConfigError("camera.far", f"must be beyond the table ({cam.z} m), got {cam.far}")
    return cam, note


def _params(cfg):
    from dataclasses import fields

    from zoo.sim.execute import SimParams
    from zoo.sim.gripper import GripperParams
    from zoo.sim.world import PhysicsParams

    out = []
    for key, cls in (("gripper", GripperParams), ("execution", SimParams), ("physics", PhysicsParams)):
        node = dict(cfg.get(key) or {})
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(node) - names)
        if unknown:
            raise ConfigError(f"{key}.{unknown[0]}", f"unknown key; expected one of {', '.join(sorted(names))}")
        out.append(cls(**node))
    grip, exe, phys = out
    grip.validate("gripper")
    exe.validate("execution")
    if not phys.time_step > 0:
        raise ConfigError("physics.time_step", f"must be > 0, got {phys.time_step}")
    if int(phys.solver_iterations) < 1:
        raise ConfigError("physics.solver_iterations", f"must be >= 1, got {phys.solver_iterations}")
    if int(phys.settle_steps) < 0:
        raise ConfigError("physics.settle_steps", f"must be >= 0, got {phys.settle_steps}")
    if phys.table_rgba is not None:
        rgba = list(phys.table_rgba)
        if len(rgba) != 4 or not all(isinstance(c, (int, float)) and 0 <= c <= 1 for c in rgba):
            raise ConfigError("physics.table_rgba", f"must be [r, g, b, a] in [0, 1] or null, got {rgba}")
        from dataclasses import replace

        phys = replace(phys, table_rgba=tuple(float(c) for c in rgba))
    return grip, exe, phys


def _ortho_available() -> bool:
    try:
        return importlib.util.find_spec("zoo.ortho.grasps") is not None
    except ModuleNotFoundError:
        return False


def _take_objects(argv: list[str]) -> tuple[list[str], list[str] | None]:
    """Pull ``objects=...`` out of the overrides and parse it with Hydra's override grammar.

    ``configs/objects/`` is a config group (the object datasets of the orthographic thread), so
    Hydra would read ``objects=[...]`` as a choice of that group; the value is set on the
    composed config instead.
    """
    from hydra.core.override_parser.overrides_parser import OverridesParser

    rest, value = [], None
    for a in argv:
        if a.startswith("objects=") or a.startswith("+objects=") or a.startswith("++objects="):
            try:
                ov = OverridesParser.create().parse_overrides([a.lstrip("+")])[0]
            except Exception as exc:
                raise ConfigError("objects", f"bad override syntax: {str(exc).strip().splitlines()[0]}") from None
            v = ov.value()
            value = [str(x) for x in v] if isinstance(v, list) else [str(v)]
        else:
            rest.append(a)
    return rest, value


def run(argv: list[str]) -> int:
    """``zoo simulate ckpt=PATH [overrides]``."""
    from omegaconf import MissingMandatoryValue, OmegaConf, open_dict

    # as zoo.cli.common.compose_verb, with objects=... applied after composing (see _take_objects)
    overrides, show = split_args(argv)
    overrides, objects_override = _take_objects(overrides)
    cfg, _ = compose("simulate", overrides)
    with open_dict(cfg):
        if objects_override is not None:
            cfg.objects = objects_override
    if show:
        print(OmegaConf.to_yaml(cfg), end="")
        return 0
    from zoo.runtime import retain_freed_memory

    retain_freed_memory()          # an inference loop: reuse freed feature maps (see its docstring)
    try:
        ckpt = Path(cfg.ckpt)
    except MissingMandatoryValue:
        raise ConfigError("ckpt", "is required (zoo simulate ckpt=PATH)") from None
    objects = [str(o) for o in OmegaConf.to_container(cfg.objects)] if not isinstance(cfg.objects, str) else [cfg.objects]
    if not objects:
        raise ConfigError("objects", "needs at least one object, e.g. objects=[cube,mug]")
    for key in ("attempts", "grasps_per_object"):
        if int(cfg[key]) < 1:
            raise ConfigError(key, f"must be >= 1, got {cfg[key]}")
    if int(cfg.seed) < 0:
        raise ConfigError("seed", f"must be >= 0, got {cfg.seed}")
    if cfg.views not in ("top", "ortho"):
        raise ConfigError("views", f"must be top or ortho, got {cfg.views!r}")
    grip, exe, phys = _params(cfg)
    try:
        from zoo.sim.world import require_pybullet

        require_pybullet()
    except ImportError as exc:
        raise UsageError(f"{exc}") from None
    if cfg.views == "ortho" and not _ortho_available():
        raise ConfigError("views", "views=ortho needs zoo.ortho's grasps on orthographic views (zoo/ortho/grasps.py), "
                                   "which this installation does not have; use views=top")
    check_output_path(cfg.run_dir or cfg.runs_root, "run_dir" if cfg.run_dir else "runs_root", directory=True)
    import tempfile

    from zoo.sim.execute import category_table, markdown_table, run_protocol
    from zoo.sim.world import resolve_object

    cache = Path(tempfile.mkdtemp(prefix="graspzoo-sim-"))
    for name in objects:  # fail on a missing URDF before loading or creating anything
        resolve_object(name, cache)
    quiet_libraries()
    model = load_planar_model(ckpt, cfg.device)
    camera, note = camera_from_config(cfg.camera, ckpt)
    with open_dict(cfg):
        cfg.name = cfg.name or f"simulate-{model.zoo_name}"
        if cfg.run_dir is None:
            cfg.run_dir = str(new_run_dir(Path(cfg.runs_root), cfg.name))
    run_dir = Path(cfg.run_dir)
    write_run_config(cfg, "simulate")

    mode = getattr(model.hparams, "input_mode", "depth")
    n = int(cfg.grasps_per_object)

    def predict(depth, rgb):
        return model.predict_grasps(depth if mode != "rgb" else None, rgb=rgb if mode != "depth" else None, n=n)

    planner = None
    if cfg.views == "ortho":
        from zoo.sim.ortho import ortho_options, ortho_planner

        planner = ortho_planner(model, camera, exe, grip.max_opening, n, **ortho_options(cfg.get("ortho")))
    result = run_protocol(predict, objects, camera, attempts=int(cfg.attempts), grasps_per_object=n, seed=int(cfg.seed),
                          params=exe, gripper_params=grip, physics=phys,
                          images_dir=run_dir / "images" if cfg.images else None, progress=True, cache_dir=cache,
                          planner=planner)
    result["views"] = str(cfg.views)
    result["ckpt"] = str(ckpt)
    result["model"] = model.zoo_name
    result["camera_note"] = note
    table = markdown_table(result)
    if any(c["objects"] > 1 for c in result["per_category"].values()):
        table += "\n" + category_table(result)
    (run_dir / "sim_results.json").write_text(json.dumps(result, indent=2))
    (run_dir / "sim_results.md").write_text(f"# zoo simulate: {ckpt}\n\n{note}\n\n{table}")
    print(note)
    print(table, end="")
    ov = result["overall"]
    print(f"grasp success {ov['successes']}/{ov['attempts']} = {ov['grasp_success']:.1%}, "
          f"object success {ov['objects_grasped']}/{ov['objects']} = {ov['object_success']:.1%}; "
          f"of the executed grasps {ov['successes']}/{ov['executed_attempts']} = {ov['executed_success']:.1%} "
          f"({result['seconds']:.0f} s)")
    print(f"run directory: {run_dir}")
    return 0


VERB = Verb(
    name="simulate",
    help="execute a planar model's grasps in PyBullet and measure grasp success",
    run=run,
    usage="zoo simulate ckpt=PATH [--cfg job] [KEY=VALUE ...]",
    config="simulate",
    examples=("zoo simulate ckpt=checkpoints/demo/checkpoints/last.ckpt objects=[cube,mug] attempts=3",
              "zoo simulate ckpt=PATH views=ortho images=false"),
)
