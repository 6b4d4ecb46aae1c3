"""Every shell command that README.md and the pages of docs/ show runs as written, at a smoke size.

The commands come from the pages themselves (:func:`extract_docs`: README.md, then docs/*.md, each
read by tests/readme_commands.py: code blocks, indented blocks and inline code; a command shown on
several pages is one command); TABLE says how each one runs here. Each runs with ``bash -c`` as written, in a
scratch working directory, after three kinds of edits:

* placeholders become real files: ``/data/cornell`` (and the other datasets a user brings) a small
  copy in the dataset's layout written by tests/readme_data.py, ``RUN`` / ``PATH`` / ``BEST`` /
  ``best-epochNNN`` the run of an earlier command of the same thread (``after``), ``depth.tiff``
  a depth image, ``camera.yaml`` / ``depth.png`` / ``color.png`` a RealSense-style frame,
  ``object.ply`` a point cloud, ``path/to/epoch_30_iou_0.97`` a state dict of the original
  GR-ConvNet, ``../shared`` the folder beside the repository (rows needing it skip without it),
  the PostgreSQL URL ``GRASPZOO_TEST_POSTGRES``; other placeholders (``CKPT``, ``VERB``) by
  ``Case.replace``;
* ``smoke`` words are appended: Hydra overrides (the later of two wins) or options that shrink data
  and epochs to seconds;
* ``sweeps/`` and ``benchmarks/`` are copied into the working directory when a command uses them,
  so that nothing is written into the repository.

Only the cheap commands run by default (``make test``); the rest are ``slow``
(``make readme-check``, run by ``.ci/run``). A command that the table does not know, a table row
whose command left every page, a command that exits non-zero and a command whose shown output
(``$ cmd`` followed by lines) is not printed all fail.
"""
from __future__ import annotations

import json
import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest

from readme_commands import REPO, Command, Result, Workspace, extract, make_bin
import readme_data

README = REPO / "README.md"
DOCS_DIR = REPO / "docs"


def doc_pages() -> list[Path]:
    """The pages whose commands run: README.md, then docs/*.md by name."""
    return [README, *sorted(DOCS_DIR.glob("*.md"))]


def extract_docs(pages: list[Path] | None = None, root: Path = REPO) -> tuple[dict[str, Command], list[str]]:
    """The commands of every page (``extract`` of each, named by its path from the repository root),
    merged: a command on several pages keeps every place it is shown and the first shown output."""
    commands: dict[str, Command] = {}
    problems: list[str] = []
    for page in pages if pages is not None else doc_pages():
        found, bad = extract(page.read_text(), origin=page.relative_to(root).as_posix())
        problems += bad
        for text, cmd in found.items():
            have = commands.setdefault(text, Command(text))
            have.where += cmd.where
            have.expect = have.expect or cmd.expect
            have.code = have.code or cmd.code
    return commands, problems

# -- smoke sizes (the size keys of configs/data/*.yaml, configs/*.yaml and the sweeps' `sizes: smoke`) ----
PLANAR = "data.n_train=8 data.n_val=4 data.n_test=4 data.batch_size=4 data.num_workers=0 data.image_size=64"
REAL = "data.image_size=64 data.batch_size=2 data.num_workers=0"           # cornell / jacquard copies
SHORT = ("trainer.max_epochs=1 ++trainer.limit_train_batches=2 ++trainer.limit_val_batches=1 "
         "++trainer.limit_test_batches=1")
SMALL_CNN = "model.channels=4"                                               # gaussian_gcnn, grconvnet
TOG = "data.n_instances_per_class=2 data.num_points=256 data.grasps_per_sample=8 data.batch_size=4"
TOG_V2 = "model.width=4 model.npoints=[32,8] model.knn=8"
TOG_V1 = "model.width=4"
TASKGRASP = "data.num_points=256 data.grasps_per_sample=8 data.batch_size=4 data.max_cloud_points=2048"
OBJECTS = "objects.n_per_class=4 objects.n_points=256"
PLAN = "scenes.instances=1 scenes.classes=[mug,knife] images=1"
SIM = "attempts=1"
DEMO_CKPT = "checkpoints/demo/checkpoints/last.ckpt"


@dataclass(frozen=True)
class Case:
    thread: str | None = None     # commands of one thread share a working directory (None: a directory of its own)
    smoke: str = ""               # words appended to the command
    after: tuple[str, ...] = ()   # commands (README or SETUP) of the thread that must have run; the last one's
                                  # run gives RUN, PATH, BEST and best-epochNNN
    data: tuple[str, ...] = ()    # readme_data.WRITERS keys (at /data/<key>), readme_data.FILES keys (at that path),
                                  # "objects.csv", "cornell-pcd", "../shared" (the repository's neighbour shared/)
    replace: tuple[tuple[str, str], ...] = ()   # (placeholder, text) replaced in the command before it runs
    copy: tuple[str, ...] = ()    # repository folders copied into the working directory
    prints: tuple[str, ...] = ()  # text the output must contain
    files: tuple[str, ...] = ()   # globs (in the working directory) that must match after the run
    cheap: bool = False           # runs in the default suite; otherwise marked slow
    skip: str | None = None       # not run here, with the reason
    needs: str | None = None      # "cuda" | "postgres" | "shared": skipped when absent
    xfail: str | None = None      # known broken (strict: a fix makes the marker fail until it is removed)
    fails_with: str = ""          # with xfail: text of the known failure; another failure fails the test
    timeout: int = 900


SKIP_SYNOPSIS = "a synopsis of the command line (placeholders for the verb or spec), not a command"
FIT = "planar-fit"
DEMO = "demo"
SHARED = REPO.parent / "shared"            # `../shared` seen from the repository root; absent in CI
PEER_GRCONVNET = SHARED / "peer-weights" / "grconvnet3-cornell-rgbd-ch16-epoch_30_iou_0.97"
TOG_FIT = "OMP_NUM_THREADS=1 python -m zoo fit model=tog_v2 data=synthetic_tog trainer.max_epochs=8 callbacks=minimal"
IMPORT = "python -m zoo import path/to/epoch_30_iou_0.97 out=checkpoints/imported/grconvnet.ckpt pixel_size=0.0012"
FRAME_PY = "python block: import math"
SHARED_IMPORT = ("python -m zoo import ../shared/peer-weights/grconvnet3-cornell-rgbd-ch16-epoch_30_iou_0.97 "
                 "out=gr.ckpt pixel_size=0.0012")
THESIS_SMOKE = "objects=[restaurant/mug/0,restaurant/bottle/0] attempts=1"

# Commands that are not in the README or docs/ but that their commands need first.
SETUP: dict[str, Case] = {
    # what `make demo` trains (run_dir=checkpoints/demo), at smoke size: the checkpoint the README's
    # demo-checkpoint commands (classify, simulate, predict, export, the Python snippet) take
    f"python -m zoo fit experiment=demo run_dir=checkpoints/demo": Case(thread=DEMO, smoke=f"{PLANAR} {SHORT}"),
}
DEMO_FIT = next(iter(SETUP))
# what `make demo` draws its overlay on (the Makefile's next step): the scene of the tour's predict
DEMO_SCENE = "python -m zoo data make synthetic_planar --out checkpoints/demo/scenes --n 1 --size 300x300 --seed 7 --depth z"
SETUP[DEMO_SCENE] = Case(thread=DEMO, files=("checkpoints/demo/scenes/01/pcd0100d.tiff",))

TABLE: dict[str, Case] = {
    # -- quick start / tests
    "make demo": Case(thread="make-demo", prints=("run directory:",), files=("checkpoints/demo/overlay.png",),
                      timeout=3600),
    "make test": Case(skip="what CI runs (.ci/run: make test, then make readme-check); running it here would recurse"),
    "make readme-check": Case(skip="runs this file's slow commands: CI runs it after make test (.ci/run)"),
    "make bench": Case(thread=DEMO, after=(DEMO_FIT,), copy=("benchmarks",), files=("benchmarks/RESULTS.md",),
                       timeout=3600),
    ".venv/bin/python benchmarks/run_all.py --full": Case(
        thread=DEMO, after=(DEMO_FIT,), copy=("benchmarks",), needs="cuda",
        smoke="--only viewplan_speed good_descriptor"),
    # -- train, resume, evaluate
    ".venv/bin/python -m zoo fit": Case(thread=FIT, smoke=f"{PLANAR} {SHORT}", prints=("run directory:",)),
    ".venv/bin/python -m zoo fit model=ggcnn2 data.batch_size=16 trainer.max_epochs=30": Case(smoke=f"{PLANAR} {SHORT}"),
    ".venv/bin/python -m zoo fit data.input=rgbd": Case(smoke=f"{PLANAR} {SHORT}"),
    ".venv/bin/python -m zoo fit trainer=gpu logger=tensorboard": Case(smoke=f"{PLANAR} {SHORT}", needs="cuda"),
    ".venv/bin/python -m zoo fit --cfg job": Case(cheap=True, prints=("model:", "data:", "trainer:")),
    ".venv/bin/python -m zoo fit resume=checkpoints/ggcnn/RUN": Case(
        thread=FIT, after=(".venv/bin/python -m zoo fit",), smoke=f"{PLANAR} {SHORT}", prints=("resuming",)),
    ".venv/bin/python -m zoo fit resume=checkpoints/ggcnn/RUN trainer.max_epochs=40": Case(
        thread=FIT, after=(".venv/bin/python -m zoo fit",), smoke=f"{PLANAR} {SHORT} trainer.max_epochs=2",
        prints=("changed trainer.max_epochs",)),
    ".venv/bin/python -m zoo test ckpt=checkpoints/ggcnn/RUN/checkpoints/last.ckpt": Case(
        thread=FIT, after=(".venv/bin/python -m zoo fit",), smoke=f"{PLANAR} {SHORT}", prints=("test/acc_iou25",)),
    ".venv/bin/python -m zoo models": Case(cheap=True, prints=("ggcnn", "tog_v2")),
    "python -m zoo models": Case(cheap=True, prints=("gaussian_gcnn",)),
    "python -m zoo fit model.optim.lr=-1": Case(cheap=True),
    "zoo VERB --help": Case(cheap=True, replace=(("VERB", "fit"),), prints=("config groups (GROUP=CHOICE", "keys (KEY=VALUE")),
    # -- Cornell and Jacquard
    "python -m zoo data convert cornell /data/cornell": Case(data=("cornell-pcd",),
                                                            files=("userdata/cornell/01/pcd0100d.tiff",)),
    "python -m zoo fit data=cornell data.root=/data/cornell": Case(data=("cornell",), smoke=f"{REAL} {SHORT}"),
    "python -m zoo fit data=jacquard data.root=/data/jacquard data.split=object": Case(
        thread="jacquard", data=("jacquard",), smoke=f"{REAL} {SHORT}", files=("checkpoints/ggcnn/*/split.json",)),
    "python -m zoo fit data=cornell data.root=/data/cornell data.split=object data.objects_csv=objects.csv": Case(
        data=("cornell", "objects.csv"), smoke=f"{REAL} {SHORT}"),
    "python -m zoo test ckpt=PATH data=jacquard data.root=/data/jacquard +jacquard_output=preds/": Case(
        thread="jacquard", after=("python -m zoo fit data=jacquard data.root=/data/jacquard data.split=object",),
        data=("jacquard",), smoke=f"{REAL} {SHORT}", files=("preds/*",)),
    # -- Gaussian-guided GCNN, GR-ConvNet, the ablation
    "python -m zoo fit model=gaussian_gcnn model.dcn=false": Case(smoke=f"{PLANAR} {SHORT} {SMALL_CNN}"),
    "python -m zoo fit model=gaussian_gcnn model.targets.sigma_q=0.1 model.decoding.nms_window=15": Case(
        smoke=f"{PLANAR} {SHORT} {SMALL_CNN}"),
    **{f"python -m zoo fit experiment=ablation_{row}": Case(thread="ablation", smoke=f"{PLANAR} {SHORT} {SMALL_CNN}")
       for row in ("baseline", "glff", "ggt", "dcn", "glff_ggt", "full", "grconvnet")},
    "python -m zoo test experiment=ablation_full ckpt=checkpoints/ablation_full/RUN/checkpoints/last.ckpt": Case(
        thread="ablation", after=("python -m zoo fit experiment=ablation_full",), smoke=f"{PLANAR} {SHORT}",
        prints=("test/acc_iou45_ang15",)),
    "OMP_NUM_THREADS=1 python -m zoo sweep sweeps/gaussian_ablation_seeds.yaml size=cpu --workers 2": Case(
        thread="ablation-cpu", copy=("sweeps",),
        smoke=("--trials 2 data.n_train=8 data.n_val=4 data.n_test=4 data.image_size=64 data.batch_size=4 "
               "trainer.max_epochs=2 callbacks.plateau.min_epochs=1 callbacks.precise_bn.batches=1"),
        files=("sweeps/runs/gaussian_ablation_seeds/trial-0001/test_items.csv",)),
    "python -m zoo sweep report sweeps/gaussian_ablation_seeds.yaml size=cpu": Case(
        thread="ablation-cpu", copy=("sweeps",), files=("sweeps/reports/gaussian_ablation_seeds/report.md",),
        after=("OMP_NUM_THREADS=1 python -m zoo sweep sweeps/gaussian_ablation_seeds.yaml size=cpu --workers 2",)),
    # -- sweeps
    "python -m zoo sweep sweeps/gaussian_sigma.yaml --trials 4": Case(thread="sigma", copy=("sweeps",), smoke="--trials 2"),
    "python -m zoo sweep report gaussian_sigma": Case(thread="sigma", copy=("sweeps",),
                                                      after=("python -m zoo sweep sweeps/gaussian_sigma.yaml --trials 4",),
                                                      files=("sweeps/reports/gaussian_sigma/report.md",)),
    "python -m zoo sweep sweeps/gaussian_ablation.yaml size=full": Case(
        copy=("sweeps",), needs="cuda", smoke=f"--trials 1 {PLANAR} {SHORT} {SMALL_CNN}"),
    "python -m zoo sweep sweeps/angle_bins.yaml --trials 4 --workers 2 data.batch_size=8": Case(
        copy=("sweeps",), smoke="--trials 2"),
    "python -m zoo sweep sweeps/gaussian_sigma.yaml size=full --storage postgresql://USER:PASS@HOST/graspzoo": Case(
        copy=("sweeps",), needs="cuda+postgres", smoke=f"--trials 1 {PLANAR} {SHORT} {SMALL_CNN}"),
    # -- task-oriented grasping
    "python -m zoo fit model=tog_v2 data=synthetic_tog": Case(thread="tog-block", smoke=f"{TOG} {TOG_V2} {SHORT}"),
    "python -m zoo fit model=tog_v2 data=synthetic_tog data.split=task data.views=partial": Case(
        smoke=f"{TOG} {TOG_V2} {SHORT}"),
    "python -m zoo fit model=tog_v1 data=synthetic_tog": Case(smoke=f"{TOG} {TOG_V1} {SHORT}"),
    "python -m zoo fit model=tog_v2 data=taskgrasp data.root=/data/taskgrasp model.num_classes=128": Case(
        data=("taskgrasp",), smoke=f"{TASKGRASP} {TOG_V2} {SHORT}"),
    "python -m zoo sweep sweeps/tog_lambda.yaml": Case(copy=("sweeps",), smoke="--trials 2"),
    "python -m zoo sweep sweeps/tog_coupling.yaml": Case(
        copy=("sweeps",), smoke="--trials 2"),
    "OMP_NUM_THREADS=1 python -m zoo fit model=tog_v2 data=synthetic_tog trainer.max_epochs=8 callbacks=minimal": Case(
        thread="tog", smoke=f"{TOG} {TOG_V2} {SHORT}"),
    "zoo test ckpt=BEST data=synthetic_tog": Case(
        thread="tog", after=("OMP_NUM_THREADS=1 python -m zoo fit model=tog_v2 data=synthetic_tog trainer.max_epochs=8 "
                             "callbacks=minimal",),
        smoke=f"{TOG} {SHORT}", prints=("test/instance_map", "test/class_map", "test/task_map")),
    # -- orthographic objects
    "python -m zoo classify data=synthetic_objects model.k=3 model.bins=15": Case(smoke=OBJECTS),
    "python -m zoo classify model.feature=ggcnn ckpt=checkpoints/demo/checkpoints/last.ckpt": Case(
        thread=DEMO, after=(DEMO_FIT,), smoke=OBJECTS),
    "python -m zoo classify objects=modelnet10 objects.root=/data/ModelNet10": Case(
        data=("ModelNet10",), smoke="objects.n_points=256"),
    "python -m zoo classify objects=restaurant objects.root=/data/restaurant eval.protocol=cv": Case(
        data=("restaurant",), smoke="objects.n_points=256 eval.folds=2"),
    "python -m zoo sweep sweeps/gaussian_ablation_seeds.yaml": Case(
        thread="seeds", copy=("sweeps",), smoke="--trials 2",
        files=("sweeps/runs/gaussian_ablation_seeds/trial-0000/test_items.csv",
               "sweeps/runs/gaussian_ablation_seeds/trial-0001/convergence.json")),
    "python -m zoo sweep report sweeps/gaussian_ablation_seeds.yaml": Case(
        thread="seeds", copy=("sweeps",), after=("python -m zoo sweep sweeps/gaussian_ablation_seeds.yaml",),
        prints=("report:",), files=("sweeps/reports/gaussian_ablation_seeds/learning_curves.png",
                                     "sweeps/reports/gaussian_ablation_seeds/accuracy_vs_iou.png")),
    "python -m zoo sweep sweeps/good_k.yaml": Case(thread="good_k", copy=("sweeps",), smoke="--trials 4"),
    "python -m zoo sweep report sweeps/good_k.yaml": Case(thread="good_k", copy=("sweeps",),
                                                          after=("python -m zoo sweep sweeps/good_k.yaml",),
                                                          files=("sweeps/reports/good_k/report.md",)),
    # -- simulation
    "python -m zoo simulate ckpt=checkpoints/demo/checkpoints/last.ckpt": Case(
        thread=DEMO, after=(DEMO_FIT,), smoke=f"objects=[cube,synthetic/box/0] {SIM}"),
    "python -m zoo simulate ckpt=PATH objects=[mug,duck,synthetic/box/0] attempts=5": Case(
        thread=DEMO, after=(DEMO_FIT,), smoke=SIM),
    "python -m zoo simulate ckpt=checkpoints/demo/checkpoints/last.ckpt objects=[random_urdfs/000,random_urdfs/010,random_urdfs/020,random_urdfs/030,random_urdfs/040,random_urdfs/050,random_urdfs/060,random_urdfs/070,random_urdfs/080,random_urdfs/090,random_urdfs/100,random_urdfs/110,random_urdfs/120,random_urdfs/130,random_urdfs/140,random_urdfs/150,random_urdfs/160,random_urdfs/170,random_urdfs/180,random_urdfs/190,random_urdfs/200,random_urdfs/210,random_urdfs/220,random_urdfs/230,random_urdfs/240,random_urdfs/250,random_urdfs/260,random_urdfs/270,random_urdfs/280,random_urdfs/290] images=false": Case(
        thread=DEMO, after=(DEMO_FIT,), smoke=f"objects=[random_urdfs/000] {SIM}", files=("checkpoints/simulate-*/*/sim_objects.jsonl",)),
    "python -m zoo simulate mode=false_positives ckpt=checkpoints/demo/checkpoints/last.ckpt": Case(
        thread=DEMO, after=(DEMO_FIT,), smoke="false_positives.scenes=2",
        files=("checkpoints/false-positives/*/false_positives.csv",)),
    "python -m zoo simulate mode=false_positives ckpt=oracle": Case(
        smoke="false_positives.scenes=2", prints=("| oracle | 2 | 2/2 = 100.0% |",)),
    "python -m zoo simulate ckpt=PATH preset=thesis views=ortho": Case(
        thread=DEMO, after=(DEMO_FIT,), smoke=THESIS_SMOKE),
    "python -m zoo simulate ckpt=PATH preset=thesis views=top": Case(
        thread=DEMO, after=(DEMO_FIT,), smoke=THESIS_SMOKE),
    "zoo fit experiment=demo data.n_train=600 data.n_val=100 trainer.max_epochs=2": Case(smoke=f"{PLANAR} {SHORT}"),
    "zoo fit data=synthetic_ortho": Case(smoke=f"{PLANAR} {SHORT}"),
    "python -m zoo fit experiment=ortho_demo run_dir=checkpoints/ortho_demo callbacks=minimal": Case(
        thread="ortho", smoke=f"{PLANAR} {SHORT}", files=("checkpoints/ortho_demo/checkpoints/best-epoch000.ckpt",)),
    "python -m zoo simulate ckpt=checkpoints/ortho_demo/checkpoints/best-epoch000.ckpt preset=thesis views=ortho": Case(
        thread="ortho", after=("python -m zoo fit experiment=ortho_demo run_dir=checkpoints/ortho_demo callbacks=minimal",),
        smoke=THESIS_SMOKE),
    # -- the README's tour (its simulate and sweep commands are the simulation and sweeps rows)
    "python -m zoo predict ckpt=checkpoints/demo/checkpoints/last.ckpt input=checkpoints/demo/scenes/01/pcd0100d.tiff "
    "vis=maps output=maps.png": Case(thread=DEMO, after=(DEMO_FIT, DEMO_SCENE), prints=('"grasps"', '"overlay": "maps.png"'),
                                     files=("maps.png",)),
    # -- predict, export, own code
    ".venv/bin/python -m zoo predict ckpt=checkpoints/demo/checkpoints/last.ckpt input=depth.tiff n=5": Case(
        thread=DEMO, after=(DEMO_FIT,), data=("depth.tiff",), prints=('"grasps"',), files=("depth_grasps.png",)),
    "python -m zoo export ckpt=checkpoints/demo/checkpoints/last.ckpt format=onnx": Case(
        thread=DEMO, after=(DEMO_FIT,), files=("checkpoints/demo/checkpoints/last.onnx",)),
    "python -m zoo export ckpt=PATH format=onnx out=model.onnx opset=19 check=true": Case(
        thread=DEMO, after=(DEMO_FIT,), files=("model.onnx",)),
    "python block: import zoo": Case(thread=DEMO, after=(DEMO_FIT,), data=("depth.tiff",)),
    ".venv/bin/python -m zoo data make synthetic_planar --out data/synthetic --n 500": Case(
        smoke="--n 2 --size 160x120", files=("data/synthetic/01/pcd0100d.tiff",)),
    # -- the real-mesh set: labelled by physics at smoke size, re-rendered from the committed named-object labels
    "python -m zoo data make kuka_diverse --out data/kuka_diverse --workers 2": Case(
        smoke="--objects 1,10 --scenes-per-object 1 --budget 4 --positions 8 --image-size 128 --workers 1",
        prints=("2 scenes, 2 labelled",), files=("data/kuka_diverse/train/random_001/0_random_001_grasps.txt",
                                                  "data/kuka_diverse/test/random_010/0_random_010_perfect_depth.tiff")),
    "python -m zoo data make kuka_diverse --out data/kuka_rendered --from-labels datasets/kuka_diverse/labels": Case(
        copy=("datasets",), replace=(("datasets/kuka_diverse/labels", "datasets/kuka_diverse/labels/named.npz"),),
        prints=("rendered from the labels",), files=("data/kuka_rendered/named/duck/0_duck_RGB.png",)),
    "python benchmarks/kuka_reexecute.py": Case(
        copy=("datasets", "benchmarks"), smoke="--n 3 --labels datasets/kuka_diverse/labels/named.npz",
        prints=("positives: ", "lifted again")),
    # -- foreign checkpoints, camera frames, TOG on a point cloud
    IMPORT: Case(thread="import", data=("path/to/epoch_30_iou_0.97",), prints=("input_mode: rgbd",),
                 files=("checkpoints/imported/grconvnet.ckpt",)),
    "python -m zoo predict ckpt=CKPT camera=camera.yaml input=depth.png rgb=color.png n=3": Case(
        thread="import", after=(IMPORT,), data=("camera-frame",),
        replace=(("ckpt=CKPT", "ckpt=checkpoints/imported/grconvnet.ckpt"),), prints=('"grasps"', '"pixel_size": 0.0012')),
    FRAME_PY: Case(thread="frame", cheap=True, files=("frame/depth.png", "frame/color.png", "frame/camera.yaml")),
    SHARED_IMPORT: Case(thread="frame", data=("../shared",), needs="shared", prints=("channels: 16",),
                        files=("gr.ckpt",)),
    "python -m zoo predict ckpt=gr.ckpt camera=frame/camera.yaml input=frame/depth.png rgb=frame/color.png n=1": Case(
        thread="frame", after=(FRAME_PY, SHARED_IMPORT), needs="shared",
        # what the README says this prints
        prints=('"scale": [\n      0.95625,\n      0.9416666666666667', '"crop": [\n      194,\n      114,\n      224,\n      224',
                '"resized": [\n      612,\n      452')),
    "python -m zoo tog predict ckpt=CKPT cloud=object.ply task=pour object_class=mug n=10 output=grasps.json": Case(
        thread="tog", after=(TOG_FIT,), data=("object.ply",), replace=(("ckpt=CKPT", "ckpt=BEST"),),
        smoke="anchors=200", files=("grasps.json",)),
    # -- view planning
    "python -m zoo plan report ckpt=checkpoints/tog_v2/RUN/checkpoints/best-epochNNN.ckpt scenes.instances=4": Case(
        thread="tog-block", after=("python -m zoo fit model=tog_v2 data=synthetic_tog",), smoke=PLAN),
    "python -m zoo plan report pipeline.affordance=oracle pipeline.scorer=oracle": Case(smoke=PLAN),
    "python -m zoo fit model=tog_v2 data=synthetic_tog data.views=partial trainer.max_epochs=30 "
    "+trainer.max_time=00:00:14:00": Case(thread="plan", smoke=f"{TOG} {TOG_V2} {SHORT}"),
    "zoo plan report ckpt=BEST scenes.instances=4": Case(
        thread="plan", smoke=PLAN,
        after=("python -m zoo fit model=tog_v2 data=synthetic_tog data.views=partial trainer.max_epochs=30 "
               "+trainer.max_time=00:00:14:00",)),
    "python -m zoo plan report ckpt=BEST scenes.family=all "
    "'scenes.pairs=[pan-pour,watering_can-dispense,brush-brush,cup-drink]' scenes.instances=5": Case(
        thread="plan", smoke="scenes.instances=1 images=1 pipeline.oracle_candidates=2",
        after=("python -m zoo fit model=tog_v2 data=synthetic_tog data.views=partial trainer.max_epochs=30 "
               "+trainer.max_time=00:00:14:00",), files=("checkpoints/plan-report/*/plan_table.csv", "checkpoints/plan-report/*/plan_sign_tests.csv")),
    # -- synopses in the prose
    "python -m zoo fit | test | predict | export | models | data | sweep | classify | plan | simulate": Case(skip=SKIP_SYNOPSIS),
    "zoo VERB ...": Case(skip=SKIP_SYNOPSIS),
    "python -m zoo VERB ...": Case(skip=SKIP_SYNOPSIS),
    "zoo sweep SPEC.yaml": Case(skip=SKIP_SYNOPSIS),
    "zoo test ckpt=RUN/checkpoints/X.ckpt": Case(skip=SKIP_SYNOPSIS),
    "zoo data make kuka_diverse": Case(skip=SKIP_SYNOPSIS),     # a heading; its commands are rows above
    "zoo repro RUN": Case(skip=SKIP_SYNOPSIS),               # run by tests/test_provenance.py on a tiny fit
    "OMP_NUM_THREADS=1 python -m zoo repro studies/gaussian_ablation/records/runs/trial-0024 out=/tmp/repro24": Case(
        skip="a study trial trained again at its protocol (about 20 min of one core); zoo repro itself is tested on a "
             "tiny fit in tests/test_provenance.py"),
    "zoo sweep report": Case(skip=SKIP_SYNOPSIS),
    "zoo import out=": Case(skip=SKIP_SYNOPSIS),             # refusals: tests/test_hostile_runs.py
    "zoo sweep --workers N": Case(skip=SKIP_SYNOPSIS),       # SIGTERM: tests/test_sweep_kills.py
    "zoo predict max_megapixels=": Case(skip=SKIP_SYNOPSIS),  # tests/test_hostile_files.py
    "zoo fit: error: data.batch_size: must be an integer, got 1.5": Case(
        skip="the output line of the command before it in the prose, not a command"),
}


# -- running one command ---------------------------------------------------------------------------------
def check_result(result: Result, expect: list[str] = (), prints: tuple[str, ...] = ()) -> None:
    """Exit status 0 (2 when the README shows an error) and the shown / required output, else AssertionError."""
    want_rc = 2 if any(": error:" in line for line in expect) else 0
    assert result.rc == want_rc, (f"`{result.text}` exited {result.rc} (expected {want_rc}) after {result.seconds:.0f} s; "
                                  f"last 20 lines:\n{result.tail()}")
    for line in list(expect) + list(prints):
        assert line in result.output, f"`{result.text}` did not print {line!r}; last 20 lines:\n{result.tail()}"


def _summary(run: Path) -> dict:
    return json.loads((run / "fit_summary.json").read_text())


def resolve(text: str, ws: Workspace, producer: Result | None) -> str:
    """Placeholders of a README command -> the files of this working directory (after ``Case.replace``)."""
    for key in readme_data.WRITERS:
        text = text.replace(f"/data/{key}", str(ws.cwd / "userdata" / key))
    if "postgresql://" in text:
        text = re.sub(r"postgresql://\S+", os.environ["GRASPZOO_TEST_POSTGRES"], text)
    if not re.search(r"\bRUN\b|=PATH\b|=BEST\b|NNN", text):
        return text
    assert producer is not None and producer.new_runs, f"`{text}` needs the run of an earlier command (Case.after)"
    run = producer.new_runs[-1]
    summary = _summary(run)
    rel = run.relative_to(ws.cwd)

    def run_dir(m: re.Match) -> str:
        assert rel.parent.as_posix() == f"checkpoints/{m.group(1)}", (
            f"the README's checkpoints/{m.group(1)}/RUN is not where `{producer.text}` wrote its run ({rel})")
        return f"{rel.as_posix()}{m.group(2)}"

    text = re.sub(r"checkpoints/([\w.-]+)/RUN(/|\b)", run_dir, text)
    if "best-epochNNN.ckpt" in text:
        best = sorted((run / "checkpoints").glob("best-epoch*.ckpt"))
        assert len(best) == 1, f"{run}: expected one best-epochNNN.ckpt, found {[b.name for b in best]}"
        text = text.replace("best-epochNNN.ckpt", best[0].name)
    text = re.sub(r"=PATH\b", f"={summary['last_checkpoint']}", text)
    text = re.sub(r"=BEST\b", f"={summary['best_checkpoint']}", text)
    return text


class Runner:
    """The working directories (one per thread) and the results of the commands run so far."""

    def __init__(self, base: Path):
        self.base = base
        self.bin = make_bin(base / "bin")
        self.spaces: dict[str, Workspace] = {}
        self.commands, _ = extract_docs()

    def workspace(self, key: str, case: Case) -> Workspace:
        thread = case.thread or f"own-{re.sub(r'[^A-Za-z0-9]+', '-', key)[:60]}"
        if thread not in self.spaces:
            self.spaces[thread] = Workspace(self.base / re.sub(r"\W+", "-", thread), self.bin)
        return self.spaces[thread]

    def prepare(self, ws: Workspace, case: Case) -> None:
        ws.copy_from_repo(*case.copy)
        for item in case.data:
            if item in readme_data.FILES:
                target = ws.cwd if item == "camera-frame" else ws.cwd / item
                if not target.exists() or item == "camera-frame" and not (target / "camera.yaml").exists():
                    readme_data.FILES[item](target)
                continue
            if item == "../shared":        # `../shared` of a command run in the working directory
                link = ws.cwd.parent / "shared"
                if not link.exists():
                    link.symlink_to(SHARED, target_is_directory=True)
                continue
            name = {"cornell-pcd": "cornell", "objects.csv": "cornell"}[item] if item not in readme_data.WRITERS else item
            root = ws.cwd / "userdata" / name
            if not root.exists():
                readme_data.WRITERS[name](root)
            if item == "cornell-pcd":           # as distributed: point clouds, no depth images yet
                for tiff in root.glob("*/pcd*d.tiff"):
                    tiff.unlink()
            if item == "objects.csv":
                shutil.copy2(root / "objects.csv", ws.cwd / "objects.csv")

    def run(self, key: str) -> Result:
        case = TABLE.get(key) or SETUP[key]
        ws = self.workspace(key, case)
        if key in ws.results:
            return ws.results[key]
        producer = None
        for dep in case.after:
            producer = self.run(dep)
            dep_case = TABLE.get(dep) or SETUP[dep]
            cmd = self.commands.get(dep)
            try:
                check_result(producer, cmd.expect if cmd else [], dep_case.prints)
            except AssertionError as exc:
                raise AssertionError(f"`{key}` needs `{dep}`, which failed: {exc}") from None
        self.prepare(ws, case)
        if key.startswith("python block:"):
            (ws.cwd / "readme_snippet.py").write_text("\n".join(self.commands[key].code) + "\n")
            text = "python readme_snippet.py"
        else:
            text = key
            for placeholder, value in case.replace:
                assert placeholder in text, f"{key!r}: replace names {placeholder!r}, which is not in the command"
                text = text.replace(placeholder, value)
            text = resolve(text, ws, producer)
        if case.smoke:
            text = f"{text} {case.smoke}"
        result = ws.run(text, timeout=case.timeout)
        ws.results[key] = result
        return result


def _needs_skip(case: Case) -> str | None:
    for need in (case.needs or "").split("+"):
        if need == "cuda":
            import torch

            if not torch.cuda.is_available():
                return "needs CUDA (trainer=gpu / size=full / --full); none on this machine"
        elif need == "shared" and not PEER_GRCONVNET.is_file():
            return (f"needs the original GR-ConvNet Cornell file at {PEER_GRCONVNET} (../shared/peer-weights, "
                    "beside the repository: not part of it)")
        elif need == "postgres" and not os.environ.get("GRASPZOO_TEST_POSTGRES"):
            return "needs a PostgreSQL server: set GRASPZOO_TEST_POSTGRES=postgresql://... (.ci/postgres.sh starts one)"
    return None


def _budget(key: str) -> int:
    """Seconds a command may take with the commands it needs first."""
    case = TABLE.get(key) or SETUP[key]
    return case.timeout + sum(_budget(dep) for dep in case.after)


def _params():
    for key, case in TABLE.items():
        marks = [pytest.mark.timeout(_budget(key) + 60)]
        if case.skip:
            marks.append(pytest.mark.skip(reason=case.skip))
        elif not case.cheap:
            marks.append(pytest.mark.slow)
        if case.xfail:
            marks.append(pytest.mark.xfail(strict=True, raises=AssertionError, reason=case.xfail))
        yield pytest.param(key, marks=marks, id=key)


@pytest.fixture(scope="module")
def runner(tmp_path_factory):
    return Runner(tmp_path_factory.mktemp("readme"))


@pytest.mark.parametrize("key", list(_params()))
def test_readme_command_runs(key, runner):
    case = TABLE[key]
    reason = _needs_skip(case)
    if reason:
        pytest.skip(reason)
    command = runner.commands.get(key)
    assert command is not None, f"TABLE row {key!r} is not a command of README.md or docs/*.md"
    result = runner.run(key)
    if case.xfail and case.fails_with and result.rc != 0 and case.fails_with not in result.output:
        pytest.fail(f"`{result.text}` is known to fail with {case.fails_with!r} but failed otherwise; last 20 lines:\n"
                    f"{result.tail()}")
    check_result(result, command.expect, case.prints)
    ws = runner.workspace(key, case)
    for pattern in case.files:
        assert list(ws.cwd.glob(pattern)), f"`{result.text}` ran but wrote nothing matching {pattern} in {ws.cwd}"


# -- the table covers the README and docs/ ----------------------------------------------------------------
def test_table_covers_every_readme_command():
    commands, problems = extract_docs()
    assert not problems, "README.md / docs/*.md code the test cannot read:\n" + "\n".join(problems)
    unknown = [f"{c.text!r} ({', '.join(c.where)})" for c in commands.values() if c.text not in TABLE]
    assert not unknown, ("README.md / docs/*.md commands without a row in TABLE (tests/test_readme_commands.py): say how each runs "
                         "at smoke size:\n" + "\n".join(unknown))
    stale = [k for k in TABLE if k not in commands]
    assert not stale, f"TABLE rows whose command is no longer in README.md or docs/*.md: {stale}"
    for key, case in {**TABLE, **SETUP}.items():
        assert not case.fails_with or case.xfail, f"{key!r}: fails_with without xfail"
        for dep in case.after:
            assert dep in TABLE or dep in SETUP, f"{key!r}: after={dep!r} is neither a README command nor in SETUP"
            dep_case = TABLE.get(dep) or SETUP[dep]
            assert dep_case.thread and dep_case.thread == case.thread, f"{key!r} and {dep!r} must share a thread"


def test_every_docs_page_is_read_and_shows_commands():
    pages = doc_pages()
    assert len(pages) > 5, f"docs/ holds {len(pages) - 1} pages"
    commands, _ = extract_docs()
    shown_on = {w.split(":")[0] for c in commands.values() for w in c.where}
    quiet = [p.relative_to(REPO).as_posix() for p in pages
             if p.relative_to(REPO).as_posix() not in shown_on and p.name not in ("reliability.md",)]
    assert not quiet, f"pages whose commands were not extracted: {quiet}"
    assert "docs/tests-and-benchmarks.md" in " ".join(commands["make readme-check"].where)


def test_commands_of_several_pages_merge(tmp_path):
    (tmp_path / "docs").mkdir()
    a, b = tmp_path / "README.md", tmp_path / "docs" / "b.md"
    a.write_text("    python -m zoo fit model=a\n")
    b.write_text("```\n$ python -m zoo fit model.lr=-1\nzoo fit: error: model.lr: must be > 0\n```\n\n"
                 "    python -m zoo fit model=a\n\n    cat notes.txt\n")
    commands, problems = extract_docs([a, b], root=tmp_path)
    assert list(commands) == ["python -m zoo fit model=a", "python -m zoo fit model.lr=-1"]
    assert commands["python -m zoo fit model=a"].where == ["README.md:1 (indented block)", "docs/b.md:6 (indented block)"]
    assert commands["python -m zoo fit model.lr=-1"].expect == ["zoo fit: error: model.lr: must be > 0"]
    assert len(problems) == 1 and problems[0].startswith("docs/b.md:8: ")


def test_readme_error_example_is_extracted_with_its_output():
    commands, _ = extract_docs()
    shown = [c for c in commands.values() if c.expect]
    assert shown and all(any(": error:" in line for line in c.expect) for c in shown)


# -- the extractor and the runner, on a small README -------------------------------------------------------
FAKE = """\
# Demo

```bash
make demo    # comment
python -m zoo fit model=a \\
    trainer.max_epochs=2   # joined
```

    for row in a b; do
      python -m zoo fit experiment=x_$row
    done
    python -m zoo sweep s.yaml && python -m zoo sweep report s.yaml

Layout:

    data/01/pcd0100r.png  pcd0100.txt
    data/02/...

```
$ python -m zoo fit model.lr=-1
zoo fit: error: model.lr: must be > 0, got -1
```

Prose with `zoo test` (a verb), `OMP_NUM_THREADS=1 python -m zoo fit
model=b` (a command) and `model.lr` (neither).

```python
print("hi")
```
"""


def test_extract_normalises_blocks_loops_chains_continuations_and_inline_code():
    commands, problems = extract(FAKE)
    assert problems == []
    assert list(commands) == [
        "make demo", "python -m zoo fit model=a trainer.max_epochs=2",
        "python -m zoo fit experiment=x_a", "python -m zoo fit experiment=x_b",
        "python -m zoo sweep s.yaml", "python -m zoo sweep report s.yaml",
        "python -m zoo fit model.lr=-1", 'python block: print("hi")',
        "OMP_NUM_THREADS=1 python -m zoo fit model=b"]
    assert commands["python -m zoo fit model.lr=-1"].expect == ["zoo fit: error: model.lr: must be > 0, got -1"]
    assert commands["make demo"].where == ["README.md:4 (fenced block)"]
    assert commands['python block: print("hi")'].code == ['print("hi")'] and not commands['python block: print("hi")'].expect
    assert commands["python -m zoo fit experiment=x_b"].where == ["README.md:10 (indented block)"]
    assert commands["OMP_NUM_THREADS=1 python -m zoo fit model=b"].where == ["README.md:24 (inline)"]


def test_extract_reports_code_it_does_not_know():
    _, problems = extract("```bash\npip install graspzoo\n```\n\n    cat notes.txt\n")
    assert len(problems) == 2
    assert "README.md:2: 'pip install graspzoo'" in problems[0]
    assert "neither commands nor a file listing" in problems[1]


def test_a_failing_or_silent_command_fails_the_check(tmp_path):
    commands, problems = extract("Run it:\n\n    python benchmarks/broken.py --n 3\n\n```\n$ python benchmarks/ok.py\nall good\n```\n")
    assert problems == [] and list(commands) == ["python benchmarks/broken.py --n 3", "python benchmarks/ok.py"]
    ws = Workspace(tmp_path / "ws", make_bin(tmp_path / "bin"))
    (ws.cwd / "benchmarks").mkdir()
    (ws.cwd / "benchmarks" / "broken.py").write_text("import sys\nprint('step', sys.argv[1:])\nsys.exit('broken: no data')\n")
    (ws.cwd / "benchmarks" / "ok.py").write_text("print('something else')\n")
    broken = ws.run("python benchmarks/broken.py --n 3")
    assert broken.rc == 1
    with pytest.raises(AssertionError, match=r"(?s)exited 1 \(expected 0\).*step \['--n', '3'\].*broken: no data"):
        check_result(broken, commands["python benchmarks/broken.py --n 3"].expect)
    silent = ws.run("python benchmarks/ok.py")
    assert silent.rc == 0
    with pytest.raises(AssertionError, match="did not print 'all good'"):
        check_result(silent, commands["python benchmarks/ok.py"].expect)


def test_a_command_past_its_time_is_ended_with_its_children(tmp_path):
    ws = Workspace(tmp_path / "ws", make_bin(tmp_path / "bin"))
    result = ws.run("sleep 60 & echo started; wait", timeout=2)
    assert result.rc == -9 and result.seconds < 30 and "started" in result.output and "timed out after 2 s" in result.output
    with pytest.raises(AssertionError, match=r"exited -9"):
        check_result(result)
