"""``zoo simulate ckpt=PATH [objects=[...]] [attempts=3] [grasps_per_object=1] [seed=0] [images=true] [report=top1]``.

With ``mode=false_positives`` (``ckpt=PATH`` or ``false_positives.ckpts=[P1,P2,...]``; ``oracle`` for the
labels themselves): the rectangle metric's false positives on ``false_positives.scenes`` synthetic scenes
(:mod:`zoo.sim.false_positives`), one row per checkpoint in ``false_positives.csv``, the scenes in
``false_positives_scenes.csv``, the table in ``false_positives.md``, everything in
``false_positives.json``.

Composes ``configs/simulate.yaml`` with the overrides (``objects=[...]`` is applied after composing:
``configs/objects/`` is a config group of another thread), loads a planar checkpoint, runs
:func:`zoo.sim.execute.run_protocol` and writes to the run directory: ``simulate_config.yaml``,
``sim_objects.jsonl`` (one line per object, appended as each object finishes: an interrupted run keeps
the finished objects, and says where they are), ``sim_results.json`` (summary, per object, per rank, every
attempt, the camera used), ``sim_results.md`` (the table) and, with ``images=true``,
``images/<object>_t<trial>.png``. The headline is the top-1 success per pose (``report=top1``);
``preset=thesis`` sets ``report=thesis`` (object success and total success first).
Mistakes are one-line errors with exit status 2: a missing or foreign checkpoint, a model of
another thread, a missing URDF, PyBullet not installed, ``views=ortho`` without ``zoo.ortho``.
"""
from __future__ import annotations

import csv
import importlib.util
import json
import math
import sys
import tempfile
from dataclasses import fields, replace
from pathlib import Path

from zoo.cli.common import UsageError, Verb, quiet_libraries, split_args
from zoo.errors import ConfigError
from zoo.runs import check_output_path, compose, load_checkpoint, new_run_dir, run_dir_of, tested_checkpoint, write_run_config
from zoo.runtime import retain_freed_memory

__all__ = ["VERB", "run", "load_planar_model", "camera_from_config", "checkpoint_runs"]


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


def _training_generator(ckpt: Path) -> dict | None:
    """Keyword arguments of the synthetic generator a checkpoint was trained on (``data.generator`` of
    its run's ``config.yaml``), ``None`` when the run config is missing or the data were not synthetic."""
    cfg_path = ckpt.resolve().parent.parent / "config.yaml"
    if not cfg_path.is_file():
        return None
    from omegaconf import OmegaConf

    try:
        data = OmegaConf.to_container(OmegaConf.load(cfg_path).get("data") or {}, resolve=False)
    except Exception:
        return None
    if not isinstance(data, dict) or data.get("source") != "synthetic":
        return None
    gen = data.get("generator") or {}
    return dict(gen) if isinstance(gen, dict) else {}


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
    from zoo.sim.world import SimCamera  # local: light entry point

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
    from zoo.sim.execute import SimParams  # local: light entry point
    from zoo.sim.gripper import GripperParams  # local: light entry point
    from zoo.sim.world import PhysicsParams  # local: light entry point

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
        phys = replace(phys, table_rgba=tuple(float(c) for c in rgba))
    return grip, exe, phys



def _seeded_params(cfg):
    """``_params(cfg)`` after checking the seed and that PyBullet loads (both modes start this way)."""
    if int(cfg.seed) < 0:
        raise ConfigError("seed", f"must be >= 0, got {cfg.seed}")
    grip, exe, phys = _params(cfg)
    try:
        from zoo.sim.world import require_pybullet  # local: light entry point

        require_pybullet()
    except ImportError as exc:
        raise UsageError(f"{exc}") from None
    return grip, exe, phys

def _trial_path(cfg) -> str:
    """``trial_path``: ``restore`` (the settled scene restored before each grasp) or ``rebuild``."""
    from zoo.sim.execute import TRIAL_PATHS  # local: light entry point

    value = str(cfg.get("trial_path", "restore"))
    if value not in TRIAL_PATHS:
        raise ConfigError("trial_path", f"must be one of {', '.join(TRIAL_PATHS)}, got {value!r}")
    return value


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
    mode = cfg.get("mode", "protocol")
    if mode not in ("protocol", "false_positives"):
        raise ConfigError("mode", f"must be protocol or false_positives, got {mode!r}")
    if mode == "false_positives":
        return _run_false_positives(cfg)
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
    if cfg.views not in ("top", "ortho"):
        raise ConfigError("views", f"must be top or ortho, got {cfg.views!r}")
    from zoo.sim.execute import REPORTS  # local: light entry point

    report = str(cfg.get("report", "top1"))
    if report not in REPORTS:
        raise ConfigError("report", f"must be one of {', '.join(REPORTS)}, got {report!r}")
    grip, exe, phys = _seeded_params(cfg)
    if cfg.views == "ortho" and not _ortho_available():
        raise ConfigError("views", "views=ortho needs zoo.ortho's grasps on orthographic views (zoo/ortho/grasps.py), "
                                   "which this installation does not have; use views=top")
    check_output_path(cfg.run_dir or cfg.runs_root, "run_dir" if cfg.run_dir else "runs_root", directory=True)
    from zoo.sim.execute import category_table, markdown_table, run_protocol, summary_line  # local: light entry point
    from zoo.sim.world import resolve_object  # local: light entry point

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
        from zoo.sim.ortho import ortho_options, ortho_planner  # local: light entry point

        planner = ortho_planner(model, camera, exe, grip.max_opening, n, **ortho_options(cfg.get("ortho")))
    stream = run_dir / "sim_objects.jsonl"
    stream.write_text("")
    finished = []

    def on_object(record):  # appended as each object finishes: Ctrl-C keeps the finished objects
        with open(stream, "a") as f:
            f.write(json.dumps(record) + "\n")
        finished.append(record["object"])

    print(f"per-object results: {stream} (appended as each object finishes)")
    try:
        result = run_protocol(predict, objects, camera, attempts=int(cfg.attempts), grasps_per_object=n, seed=int(cfg.seed),
                              params=exe, gripper_params=grip, physics=phys,
                              images_dir=run_dir / "images" if cfg.images else None, progress=True, cache_dir=cache,
                              planner=planner, trial_path=_trial_path(cfg), on_object=on_object)
    except KeyboardInterrupt:
        print(f"interrupted: {len(finished)} of {len(objects)} objects finished, their results in {stream}", file=sys.stderr)
        return 130
    result["views"] = str(cfg.views)
    result["ckpt"] = str(ckpt)
    result["model"] = model.zoo_name
    result["camera_note"] = note
    result["report"] = report
    table = markdown_table(result, report)
    if any(c["objects"] > 1 for c in result["per_category"].values()):
        table += "\n" + category_table(result, report)
    line = summary_line(result, report)
    (run_dir / "sim_results.json").write_text(json.dumps(result, indent=2))
    (run_dir / "sim_results.md").write_text(f"# zoo simulate: {ckpt}\n\n{note}\n\n{table}\n{line}\n")
    print(note)
    print(table, end="")
    print(f"{line} ({result['seconds']:.0f} s)")
    print(f"run directory: {run_dir}")
    return 0


def _fp_checkpoints(cfg) -> list[str]:
    """``false_positives.ckpts`` (a list) if given, else ``ckpt``; ``oracle`` stands for the labels themselves."""
    from omegaconf import MissingMandatoryValue, OmegaConf

    fp = cfg.get("false_positives") or {}
    listed, runs_dir = fp.get("ckpts"), fp.get("runs_dir")
    if runs_dir is not None:
        if listed is not None:
            raise ConfigError("false_positives.runs_dir", "give either false_positives.ckpts or false_positives.runs_dir, not both")
        root = Path(str(runs_dir))
        if not root.is_dir():
            raise ConfigError("false_positives.runs_dir", f"not a folder: {root}")
        name = str(fp.get("checkpoint") or "last.ckpt")
        if name == "tested":        # the checkpoint each run tested (test_best=true: the best on validation)
            paths = [tested_checkpoint(m, "false_positives.runs_dir") for m in sorted(root.glob("*/test_metrics.json"))]
            if not paths:
                raise ConfigError("false_positives.runs_dir", f"no run in {root} has a test_metrics.json (runs fitted with test_best=true)")
            return paths
        paths = sorted(str(p) for p in root.glob(f"*/checkpoints/{name}"))
        if not paths:
            raise ConfigError("false_positives.runs_dir", f"no run in {root} holds checkpoints/{name}")
        return paths
    if listed is not None:
        key = "false_positives.ckpts"
        paths = [str(p) for p in OmegaConf.to_container(listed)] if OmegaConf.is_list(listed) else [str(listed)]
    else:
        key = "ckpt"
        try:
            paths = [str(cfg.ckpt)]
        except MissingMandatoryValue:
            raise ConfigError("ckpt", "is required (zoo simulate mode=false_positives ckpt=PATH, "
                                      "or false_positives.ckpts=[P1,P2,...])") from None
    if not paths:
        raise ConfigError(key, "needs at least one checkpoint")
    for p in paths:
        if p != "oracle" and not Path(p).is_file():
            raise ConfigError(key, f"checkpoint not found: {p}")
    return paths


DEFAULT_CAMERA = {"match_ckpt": True, "size": [300, 300], "height": 0.65, "fov_metres": 0.45, "near": 0.05, "far": 2.0}


def checkpoint_runs(paths, labels=None, camera_cfg=None, device: str = "cpu"):
    """The runs of :func:`zoo.sim.false_positives.false_positives_table` for checkpoint ``paths`` (``oracle``:
    the labels): one dict each with ``label`` (default: the path), ``ckpt``, ``run_dir`` (the checkpoint's run,
    to join a study's trials on), a loader, the simulated camera matched to the training camera
    (:func:`camera_from_config`; ``camera_cfg`` as ``configs/simulate.yaml``'s ``camera``) and the training
    generator's settings (the ground truth's pixel rules), and ``note`` (the camera used). A study report calls
    ``false_positives_table(checkpoint_runs([...one checkpoint per row and seed...]), "fp.csv", scenes=30)``."""
    from omegaconf import OmegaConf

    cam_cfg = OmegaConf.create(dict(DEFAULT_CAMERA)) if camera_cfg is None else camera_cfg
    paths = [str(p) for p in paths]
    labels = [str(x) for x in (labels or paths)]
    for label, path in zip(labels, paths):
        if path == "oracle":
            camera, note = camera_from_config(cam_cfg, None)
            yield {"label": label, "ckpt": path, "run_dir": "", "model": "oracle", "camera": camera, "note": note}
            continue
        camera, note = camera_from_config(cam_cfg, Path(path))
        generator = _training_generator(Path(path)) if cam_cfg.get("match_ckpt", True) else None
        run = run_dir_of(path)
        yield {"label": label, "ckpt": path, "run_dir": str(run) if run is not None else "",
               "load": lambda p=path: load_planar_model(Path(p), device), "camera": camera, "generator": generator,
               "note": note}


def _run_false_positives(cfg) -> int:
    """``zoo simulate mode=false_positives ckpt=PATH`` (or ``false_positives.ckpts=[P1,...]``): :mod:`zoo.sim.false_positives`
    per checkpoint."""
    from omegaconf import OmegaConf, open_dict

    paths = _fp_checkpoints(cfg)
    fp = cfg.get("false_positives") or {}
    known = {"ckpts", "runs_dir", "checkpoint", "scenes", "shapes", "iou", "angle", "geometric_angle", "offset", "max_tilt", "labels"}
    unknown = sorted(set(fp) - known)
    if unknown:
        raise ConfigError(f"false_positives.{unknown[0]}", f"unknown key; expected one of {', '.join(sorted(known))}")
    default = [Path(p).parent.parent.name for p in paths] if fp.get("runs_dir") is not None else paths
    labels = list(fp.get("labels") or default)
    if len(labels) != len(paths):
        raise ConfigError("false_positives.labels", f"needs one label per checkpoint ({len(paths)}), got {len(labels)}")
    shapes = fp.get("shapes")
    shapes = None if shapes is None else ([str(shapes)] if isinstance(shapes, str) else [str(x) for x in shapes])
    from datamodules.geometry.shapes import EXTRA_SHAPES, SHAPES  # local: light entry point

    for name in shapes or ():
        if name not in SHAPES + EXTRA_SHAPES:
            raise ConfigError("false_positives.shapes", f"unknown shape {name!r}; known: {', '.join(SHAPES + EXTRA_SHAPES)}")
    if shapes is not None and not shapes:
        raise ConfigError("false_positives.shapes", "needs at least one shape name (or null for all)")
    for key in ("iou",):
        if not 0 < float(fp.get(key, 0.25)) < 1:
            raise ConfigError(f"false_positives.{key}", f"must be in (0, 1), got {fp.get(key)}")
    for key in ("angle", "geometric_angle", "max_tilt"):
        value = fp.get(key, 30.0 if key != "max_tilt" else 10.0)
        if value is not None and not 0 < float(value) <= 90:
            raise ConfigError(f"false_positives.{key}", f"must be in (0, 90] degrees, got {value}")
    if int(fp.get("scenes", 30)) < 1:
        raise ConfigError("false_positives.scenes", f"must be >= 1, got {fp.get('scenes')}")
    grip, exe, phys = _seeded_params(cfg)
    check_output_path(cfg.run_dir or cfg.runs_root, "run_dir" if cfg.run_dir else "runs_root", directory=True)
    from zoo.sim.false_positives import false_positives_table, summary_markdown  # local: light entry point

    quiet_libraries()

    with open_dict(cfg):
        cfg.name = cfg.name or "false-positives"
        if cfg.run_dir is None:
            cfg.run_dir = str(new_run_dir(Path(cfg.runs_root), cfg.name))
    run_dir = Path(cfg.run_dir)
    write_run_config(cfg, "simulate")
    angle = math.radians(float(fp.get("angle", 30.0)))
    geo = fp.get("geometric_angle")
    rows = false_positives_table(
        checkpoint_runs(paths, labels, cfg.camera, cfg.device), run_dir / "false_positives.csv", shapes=shapes, scenes=int(fp.get("scenes", 30)), seed=int(cfg.seed),
        iou=float(fp.get("iou", 0.25)), angle=angle, angle_tol=math.radians(float(geo)) if geo is not None else None,
        offset=float(fp.get("offset", 0.25)), max_tilt=math.radians(float(fp.get("max_tilt", 10.0))), params=exe,
        gripper_params=grip, physics=phys, cache_dir=Path(tempfile.mkdtemp(prefix="graspzoo-sim-")), progress=True,
        trial_path=_trial_path(cfg))
    scene_keys = ["label", "scene", "object", "shape", "index", "tilt_deg", "upright", "gt_rects", "rect_correct", "best_iou",
                  "angle_error", "sim_success", "sim_reason", "geometric", "geometric_reason", "span", "part", "rect"]
    with open(run_dir / "false_positives_scenes.csv", "w", newline="") as f:
        wr = csv.DictWriter(f, scene_keys, extrasaction="ignore")
        wr.writeheader()
        for row in rows:
            for sc in row["result"]["scenes"]:
                wr.writerow({**{k: ("" if sc.get(k) is None else sc.get(k)) for k in scene_keys}, "label": row["label"]})
    table = summary_markdown([(r["label"], r["result"]["summary"]) for r in rows])
    notes = "\n".join(f"- {r['label']}: {r['note']}" for r in rows)
    (run_dir / "false_positives.json").write_text(json.dumps(
        [{k: v for k, v in r.items() if k not in ("camera",)} for r in rows], indent=2, default=str))
    (run_dir / "false_positives.md").write_text(
        f"# zoo simulate mode=false_positives\n\n{notes}\n\n{table}\n"
        f"FP = rectangle-correct top-1 grasps that fail (counts over rectangle-correct grasps); "
        f"{OmegaConf.to_yaml(cfg.get('false_positives') or {}).strip()}\n")
    print(notes)
    print(table, end="")
    print(f"run directory: {run_dir}")
    return 0


VERB = Verb(
    name="simulate",
    help="execute a planar model's grasps in PyBullet and measure grasp success",
    run=run,
    usage="zoo simulate ckpt=PATH [--cfg job] [KEY=VALUE ...]",
    config="simulate",
    examples=("zoo simulate ckpt=checkpoints/demo/checkpoints/last.ckpt objects=[cube,mug] attempts=3",
              "zoo simulate ckpt=PATH views=ortho images=false",
              "zoo simulate mode=false_positives false_positives.ckpts=[RUN1/checkpoints/last.ckpt,RUN2/checkpoints/last.ckpt]"),
)
