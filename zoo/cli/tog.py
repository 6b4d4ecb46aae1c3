"""``zoo tog predict ckpt=CKPT cloud=FILE task=TASK [object_class=CLASS] [n=10] [output=FILE.json]
[picture=FILE.png] [anchors=400] [approaches=8] [seed=0] [cloud_scale=1] [support=true]``.

Reads a ``.ply`` / ``.pcd`` / ``.npy`` cloud (metres; ``cloud_scale=`` multiplies the coordinates
of a cloud in another unit), finds the table under the object (``support=false``: none is
looked for), samples antipodal, collision-free 6-DoF candidates from the table's free side,
scores them with the TOG checkpoint for the task, writes the ranked grasps as JSON and a picture
of the object coloured by affordance with the best grasps drawn, and prints a summary. No
candidate is exit status 1 with the reasons counted; an object whose size cannot be metres for
the gripper is a one-line error suggesting ``cloud_scale=``.
"""
from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import numpy as np

import zoo
from zoo.cli.common import Verb
from zoo.errors import ConfigError, DataError
from zoo.runs import check_output_path

__all__ = ["VERB", "run_tog", "run_tog_predict"]

USAGE = ("usage: zoo tog predict ckpt=CKPT cloud=FILE task=TASK [object_class=CLASS] [n=10] "
         "[output=FILE.json] [picture=FILE.png] [anchors=400] [approaches=8] [seed=0] [cloud_scale=1] [support=true]")
KEYS = {"ckpt", "cloud", "task", "object_class", "n", "output", "picture", "anchors", "approaches", "seed", "device",
        "cloud_scale", "support"}


def _int(opts: dict, key: str, default: int, low: int) -> int:
    try:
        value = int(opts.get(key, default))
    except (TypeError, ValueError):
        raise ConfigError(key, f"must be an int, got {opts.get(key)!r}") from None
    if value < low:
        raise ConfigError(key, f"must be >= {low}, got {value}")
    return value


def _parse(argv) -> dict:
    if isinstance(argv, dict):
        return dict(argv)
    opts = {}
    for tok in argv:
        if tok in ("-h", "--help"):
            print(USAGE)
            raise SystemExit(0)
        key, eq, value = tok.partition("=")
        if not eq:
            raise ConfigError(tok, f"expected KEY=VALUE ({USAGE})")
        if key not in KEYS:
            raise ConfigError(key, f"unknown key; expected one of {', '.join(sorted(KEYS))}")
        opts[key] = value
    return opts


def _scale(opts: dict) -> float:
    try:
        value = float(opts.get("cloud_scale", 1.0))
    except (TypeError, ValueError):
        raise ConfigError("cloud_scale", f"must be a number (metres per unit of the cloud), got {opts.get('cloud_scale')!r}") from None
    if not 0 < value < float("inf"):
        raise ConfigError("cloud_scale", f"must be > 0 (metres per unit of the cloud), got {value}")
    return value


def _bool(opts: dict, key: str, default: bool) -> bool:
    value = str(opts.get(key, default)).lower()
    if value not in ("true", "false", "1", "0", "yes", "no", "on", "off"):
        raise ConfigError(key, f"must be true or false, got {opts.get(key)!r}")
    return value in ("true", "1", "yes", "on")


def _name_or_id(value):
    return int(value) if isinstance(value, str) and value.isdigit() else value


def run_tog_predict(argv_or_cfg) -> int:
    opts = _parse(argv_or_cfg)
    for key in ("ckpt", "cloud", "task"):
        if not opts.get(key):
            raise ConfigError(key, f"is required ({USAGE})")
    n = _int(opts, "n", 10, 1)
    sampler = {"n_anchors": _int(opts, "anchors", 400, 1), "approaches": _int(opts, "approaches", 8, 1),
               "seed": _int(opts, "seed", 0, 0)}
    scale, support = _scale(opts), _bool(opts, "support", True)
    cloud = Path(opts["cloud"])
    out = check_output_path(Path(opts.get("output") or cloud.with_name(cloud.stem + "_tog_grasps.json")), "output")
    picture = check_output_path(Path(opts.get("picture") or out.with_suffix(".png")), "picture", (".png",))
    from zoo.interop.cloud_grasps import draw_cloud_grasps, predict_cloud  # local: light entry point
    from zoo.interop.clouds import read_cloud  # local: light entry point

    points, normals = read_cloud(opts["cloud"])
    points = points * scale
    model = zoo.load(opts["ckpt"], map_location=opts.get("device", "cpu"))
    if getattr(model, "thread", "") != "tog":
        raise ConfigError("ckpt", f"{opts['ckpt']} holds a {model.zoo_name} model; zoo tog predict needs a TOG "
                                  "checkpoint (tog_v1 or tog_v2)")
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            res = predict_cloud(model, points, _name_or_id(opts["task"]), object_class=_name_or_id(opts.get("object_class")),
                                normals=normals, n=n, sampler=sampler, source=str(cloud), support=support)
    except DataError:                    # the cloud itself: its message names the file
        raise
    except ValueError as exc:            # unknown task / class names
        key = "object_class" if "class" in str(exc) else "task"
        raise ConfigError(key, str(exc)) from None
    for w in caught:
        print(f"zoo tog: warning: {w.message}", file=sys.stderr)
    top = np.array([g["pose"] for g in res["grasps"]]).reshape(-1, 4, 4)
    draw_cloud_grasps(picture, res["points"], top, res["affordance"], scores=res["scores"])
    record = {"cloud": str(cloud), "ckpt": str(opts["ckpt"]), "task": opts["task"], "object_class": opts.get("object_class"),
              "points": int(len(points)), "cloud_scale": scale, "support": res["support"],
              "normals": "from the file" if normals is not None else "estimated",
              "candidates": res["candidates"], "counts": res["counts"], "picture": str(picture), "grasps": res["grasps"]}
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=2))
    best = res["grasps"][0]["score"] if res["grasps"] else None
    print(json.dumps({k: record[k] for k in ("cloud", "task", "points", "normals", "candidates", "picture")}
                     | {"output": str(out), "best_score": best}, indent=2))
    if not res["candidates"]:
        counts = res["counts"]
        why = ", ".join(f"{k.replace('_', ' ')} {v}" for k, v in counts.items() if v and k != "kept")
        print(f"zoo tog: error: no grasp candidate survived on {cloud} ({why}); "
              + ("no anchor had a partner within the gripper's opening: is the cloud in metres (cloud_scale=)? "
                 if counts["pairs"] == 0 and counts["no_partner"] else "")
              + "try more anchors= / approaches=, or a denser cloud", file=sys.stderr)
        return 1
    return 0


def run_tog(argv) -> int:
    """``zoo tog SUBCOMMAND ...``; the one subcommand is ``predict``."""
    argv = list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE)
        return 0
    if argv[0] != "predict":
        raise ConfigError("tog", f"unknown subcommand {argv[0]!r}; expected predict ({USAGE})")
    return run_tog_predict(argv[1:])


VERB = Verb(
    name="tog",
    help="task-oriented 6-DoF grasps on any point cloud (.ply, .pcd, .npy) with a TOG checkpoint",
    run=run_tog,
    usage=USAGE.removeprefix("usage: "),
    options=("predict: ckpt= (a TOG-v1/v2 checkpoint), cloud= (metres), task= (a task of the checkpoint's "
             "vocabulary), object_class=, n= (grasps to keep, 10), output= (ranked grasps, JSON), picture= (PNG), "
             "anchors= (400), approaches= (8), seed= (0), cloud_scale= (metres per unit of the cloud, 1), "
             "support= (find the table under the object and grasp from its free side, true)."),
    subverbs={"predict": "sample antipodal candidates, score them for the task, write JSON and a picture"},
    examples=("zoo tog predict ckpt=checkpoints/tog_v2/RUN/checkpoints/last.ckpt cloud=mug.ply task=pour",),
)
