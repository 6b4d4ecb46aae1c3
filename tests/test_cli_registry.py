"""The verb registry (zoo/cli/): `zoo --help` and dispatch come from one list; per-verb help."""
import ast
import sys
from pathlib import Path

import pytest

from zoo.cli import VERB_NAMES, load_verb, main, usage, verbs
from zoo.cli.common import config_keys

ROOT = Path(__file__).resolve().parent.parent

# a key (or option) each verb's --help must show; a newly registered verb must be added here
KEYS = {"fit": "ckpt_path=", "test": "ckpt=", "predict": "input=", "export": "format=onnx", "models": "zoo models",
        "data": "--out", "sweep": "--workers", "classify": "eval.protocol=", "plan": "pipeline.planners=",
        "simulate": "grasps_per_object=", "import": "pixel_size=", "tog": "cloud=", "repro": "out=DIR"}


def _listed(text: str) -> list[tuple[str, str]]:
    block = text.split("verbs:\n", 1)[1].split("\n\n", 1)[0]
    return [tuple(line.strip().split(None, 1)) for line in block.splitlines()]


def test_help_lists_every_registered_verb_with_its_one_line_help(run_zoo):
    out = run_zoo("--help")
    assert out.returncode == 0, out.stderr
    assert _listed(out.stdout) == [(v.name, v.help) for v in verbs()]
    assert [v.name for v in verbs()] == list(VERB_NAMES)
    bare = run_zoo()                                   # `zoo` alone prints the same
    assert bare.returncode == 0 and bare.stdout == out.stdout
    assert all("\n" not in v.help and v.help for v in verbs())


def test_every_verb_module_registers_itself_and_every_module_is_registered():
    modules = sorted(p.stem for p in (ROOT / "zoo" / "cli").glob("*.py") if p.stem not in ("__init__", "common"))
    assert modules == sorted(VERB_NAMES)
    for name in VERB_NAMES:
        assert load_verb(name).name == name
    assert set(KEYS) == set(VERB_NAMES)


def test_help_imports_no_config_or_training_library(run_zoo):
    code = ("import sys; from zoo.cli import main; main(['--help']); "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'hydra', 'omegaconf', 'optuna', 'lightning', 'cv2'}))")
    import subprocess

    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == "[]"


@pytest.mark.parametrize("name", VERB_NAMES)
def test_verb_help_shows_its_keys_and_an_example(name, capsys):
    assert main([name, "--help"]) == 0
    text = capsys.readouterr().out
    verb = load_verb(name)
    assert text.startswith(f"usage: zoo {name}") and verb.help in text
    assert KEYS[name] in text, text
    assert verb.examples and all(e in text for e in verb.examples)
    if verb.config:                                    # every documented key of the verb's config file is listed
        keys, groups = config_keys(verb.config)
        assert all(f"{k}={v}" in text or f"{k}.*" in text for k, v, c in keys if v or c)
        assert all(f"{g}={c}" in text for g, c, _ in groups)
    assert main(["help", name]) == 0 and capsys.readouterr().out == text


def test_help_reads_keys_from_the_config_file(tmp_path, monkeypatch):
    from zoo.cli import common
    from zoo.runs import config

    (tmp_path / "grp").mkdir()
    (tmp_path / "grp" / "a.yaml").write_text("x: 1\n")
    (tmp_path / "grp" / "b.yaml").write_text("x: 2\n")
    (tmp_path / "v.yaml").write_text("defaults:\n  - _self_\n  - grp: a\n\nalpha: 3        # the alpha\n"
                                     "                 # over two lines\nnode:            # a mapping\n  beta: x  # inner\n"
                                     "  deep:\n    gamma: 1\n")
    monkeypatch.setattr(config, "CONFIG_DIR", tmp_path)
    keys, groups = common.config_keys("v")
    assert groups == [("grp", "a", ["a", "b"])]
    assert keys == [("alpha", "3", "the alpha over two lines"), ("node", "", "a mapping"), ("node.beta", "x", "inner"),
                    ("node.deep", "", "")]


def test_unknown_verb_is_one_line_and_exit_2(run_zoo):
    out = run_zoo("frobnicate", "x=1")
    assert out.returncode == 2 and out.stdout == ""
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "frobnicate" in lines[0] and all(v in lines[0] for v in VERB_NAMES)


def test_old_spellings_still_work(capsys, tmp_path):
    # `zoo plan report` and `zoo plan report=true` are the same run; `zoo sweep report` is a sub-verb
    assert "report" in load_verb("plan").subverbs and "report" in load_verb("sweep").subverbs
    assert main(["sweep", "report"]) == 2
    assert "zoo sweep report needs a study" in capsys.readouterr().err
    assert main(["sweep", "report", "x", "--workers", "2"]) == 2     # one parser: report takes only its options
    assert "unknown option '--workers' for zoo sweep report" in capsys.readouterr().err


def test_user_errors_are_one_line_exit_2(capsys, tmp_path):
    bad = tmp_path / "empty.ckpt"
    bad.write_bytes(b"")
    for argv in (["export", f"ckpt={bad}"], ["predict", f"ckpt={bad}", "input=x.png"], ["sweep", "--trials", "x", "s.yaml"],
                 ["models", "extra"], ["data", "make", "synthetic_planar", "--out", str(tmp_path / "d"), "--n", "0"]):
        assert main(argv) == 2, argv
        err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
        assert len(err) == 1 and err[0].startswith(f"zoo {argv[0]}: error:"), (argv, err)
    assert main(["export", f"ckpt={bad}"]) == 2
    err = capsys.readouterr().err
    assert "empty.ckpt" in err and "weights_only" not in err


def test_only_the_cli_runs_and_sweep_import_hydra_or_omegaconf():
    offenders = []
    for path in sorted((ROOT / "zoo").rglob("*.py")) + sorted((ROOT / "datamodules").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel.startswith(("zoo/cli/", "zoo/runs/", "zoo/sweep/")):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else \
                [node.module or ""] if isinstance(node, ast.ImportFrom) else []
            offenders += [f"{rel}: {n}" for n in names if n.split(".")[0] in ("hydra", "omegaconf")]
    assert offenders == []


def test_sweep_package_knows_no_verb_and_optuna_private_apis_live_in_storage():
    for path in sorted((ROOT / "zoo" / "sweep").glob("*.py")):
        text = path.read_text()
        tree = ast.parse(text)
        imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        assert not any(m.startswith(("zoo.cli", "zoo.ortho", "zoo.planar", "zoo.tog", "zoo.sim")) for m in imported), path
        assert "spec.verb ==" not in text, path
        private = any(m.startswith("optuna") and "._" in m for m in imported) or "._storage" in text or "._trial_id" in text
        assert private == (path.name == "storage.py"), path


def test_sweep_report_of_a_missing_study_creates_no_storage(tmp_path, capsys):
    import yaml

    spec = tmp_path / "ghost.yaml"
    spec.write_text(yaml.safe_dump({"base": ["model=ggcnn"], "space": {"model.optim.lr": {"type": "float", "low": 1e-4, "high": 1e-2}}}))
    assert main(["sweep", "report", str(spec)]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "ghost" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ghost.yaml"]


def test_only_verbs_with_a_trial_runner_can_be_swept(tmp_path, capsys):
    import yaml

    from zoo.cli.sweep import sweepable_verbs

    assert sweepable_verbs() == tuple(v.name for v in verbs() if v.trial is not None) == ("fit", "classify")
    spec = tmp_path / "bad_verb.yaml"
    spec.write_text(yaml.safe_dump({"verb": "export", "space": {"opset": {"type": "int", "low": 17, "high": 19}}}))
    assert main(["sweep", str(spec)]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and "spec.verb" in err[0] and "fit, classify" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad_verb.yaml"]
