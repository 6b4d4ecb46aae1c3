"""zoo.runs, the library of runs the verbs are built on: what studies and users' code import, the old
names of zoo.cli.common forwarded for one release with a DeprecationWarning, and no study or script
reaching into the command line's private names."""
from __future__ import annotations

import ast
import json
import re
from pathlib import Path

import pytest

import zoo.runs
from zoo.cli import common
from zoo.errors import ConfigError

ROOT = Path(__file__).resolve().parent.parent

# the public names of zoo/cli/common.py before zoo.runs existed (its __all__ and the other names verbs imported)
OLD_COMMON = ("CONFIG_DIR", "Verb", "UsageError", "run_verb", "error_line", "quiet_libraries", "compose", "compose_verb",
              "split_args", "instantiate", "check_target", "check_targets", "ALLOWED_TARGETS", "ALLOW_TARGETS_ENV",
              "print_cfg", "new_run_dir", "resolve_run", "write_run_config", "build_trainer", "RUN_LOCK", "RunLock",
              "lock_run", "is_inside", "check_new_run_dir", "claim_run_dir", "check_no_symlinks", "metrics_table",
              "scalar_metrics", "load_checkpoint", "check_checkpoint", "check_types", "Interrupted", "RESUME_ALLOWED",
              "RESUME_LOG", "run_dir_of", "run_config", "resume_changes", "record_resume", "apply_changes", "override_keys",
              "take_from_run", "verb_help", "config_keys", "check_output_path", "is_path_key", "quote_path_overrides",
              "PATH_KEYS", "hydra_message", "START_FILES", "missing_folder", "discard_failed_start", "relocate", "flat",
              "describe")


def test_every_old_name_of_zoo_cli_common_still_resolves():
    for name in OLD_COMMON:
        assert name in vars(common) or name in common.MOVED, name


@pytest.mark.parametrize("name", sorted(common.MOVED))
def test_a_moved_name_forwards_to_zoo_runs_with_a_deprecation_warning(name):
    with pytest.warns(DeprecationWarning, match=rf"zoo\.cli\.common\.{name} moved to zoo\.runs\..*from zoo\.runs import {name}"):
        obj = getattr(common, name)
    assert obj is getattr(zoo.runs, name)
    assert name in zoo.runs.__all__ and name not in vars(common)


def test_from_import_of_a_moved_name_warns_and_an_unknown_name_is_an_attribute_error():
    with pytest.warns(DeprecationWarning, match="zoo.cli.common.run_config moved to zoo.runs.resume.run_config"):
        from zoo.cli.common import run_config
    assert run_config is zoo.runs.run_config
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        common.no_such_name  # noqa: B018


def _imports(path: Path) -> list[tuple[str, str]]:
    """``(module, name)`` of every ``from M import N`` in a Python file (``(M, "")`` for ``import M``)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            out += [(node.module, a.name) for a in node.names]
        elif isinstance(node, ast.Import):
            out += [(a.name, "") for a in node.names]
    return out


def test_graspzoo_itself_imports_no_moved_name_from_zoo_cli_common():
    offenders = []
    for folder in ("zoo", "datamodules", "studies", "benchmarks", "tools", "tests"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            if path == Path(__file__).resolve():
                continue                        # the forwarding tests above import them on purpose
            offenders += [f"{path.relative_to(ROOT)}: {n}" for m, n in _imports(path)
                          if m == "zoo.cli.common" and n in common.MOVED]
    assert offenders == []


_SH_IMPORT = re.compile(r"^\s*from\s+(zoo\.cli[\w.]*)\s+import\s+([\w ,()]+)", re.M)


def test_no_study_or_script_imports_a_private_name_of_the_cli():
    offenders = []
    for path in sorted((ROOT / "studies").rglob("*.py")) + sorted((ROOT / "benchmarks").rglob("*.py")):
        offenders += [f"{path.relative_to(ROOT)}: {m}.{n}" for m, n in _imports(path)
                      if m.startswith("zoo.cli") and (n.startswith("_") or m == "zoo.cli.common")]
    scripts = [p for p in ROOT.rglob("*.sh") if ".venv" not in p.parts]
    assert any(p.name == "publish.sh" for p in scripts)
    for path in scripts:
        for m, names in _SH_IMPORT.findall(path.read_text()):
            offenders += [f"{path.relative_to(ROOT)}: {m}.{n}" for n in re.split(r"[\s,()]+", names)
                          if n.startswith("_") or (n and m == "zoo.cli.common")]
    assert offenders == []


def test_tested_checkpoint_follows_a_moved_run_and_names_the_record(tmp_path):
    old = tmp_path / "was" / "run"
    run = tmp_path / "now" / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "checkpoints" / "epoch=3.ckpt").write_bytes(b"x")
    record = run / "test_metrics.json"
    record.write_text(json.dumps({"ckpt": str(old / "checkpoints" / "epoch=3.ckpt"), "test/acc": 0.5}))
    assert zoo.runs.tested_checkpoint(record) == str(run / "checkpoints" / "epoch=3.ckpt")
    (run / "checkpoints" / "epoch=3.ckpt").unlink()
    with pytest.raises(ConfigError, match=r"^runs_dir: .*test_metrics\.json: the tested checkpoint .*epoch=3\.ckpt is missing"):
        zoo.runs.tested_checkpoint(record, key="runs_dir")
    record.write_text("{not json")
    with pytest.raises(ConfigError, match=r"^run_dir: .*test_metrics\.json: unreadable test record"):
        zoo.runs.tested_checkpoint(record)


def test_a_config_that_does_not_compose_is_a_config_error_naming_the_key():
    with pytest.raises(ConfigError) as err:
        zoo.runs.compose("fit", ["model=no_such_model"])
    assert isinstance(err.value, zoo.runs.ComposeError) and err.value.key == "model"
    assert str(err.value).startswith("model: no config named 'no_such_model'; available: ") and "ggcnn" in str(err.value)
    with pytest.raises(zoo.runs.ComposeError, match=r"^trainer\.no_such_key: unknown config key"):
        zoo.runs.compose("fit", ["trainer.no_such_key=1"])
