"""``zoo sweep SPEC`` (an Optuna study of a verb's runs) and ``zoo sweep report NAME_or_SPEC``.

One parser (:func:`parse`) reads both: the options, ``size=smoke|full`` and Hydra overrides given
to every trial. The trials are run by the :class:`zoo.sweep.TrialRunner` of the spec's verb
(``VERB.trial`` of ``zoo/cli/<verb>.py``); a verb without one cannot be swept.
"""
from __future__ import annotations

import json
from pathlib import Path

from zoo.cli import VERB_NAMES, load_verb
from zoo.cli.common import UsageError, Verb, quiet_libraries
from zoo.errors import ConfigError
from zoo.sweep import default_storage, find_spec, load_spec, load_study, open_storage, open_study, override_value, \
    run_worker, run_workers, write_report
from zoo.sweep.spec import check_study_name, config_overrides, first_value
from zoo.sweep.storage import counts

__all__ = ["VERB", "run", "parse", "compose_for", "trial_runner", "sweepable_verbs", "report_command"]

MAX_WORKERS = 64            # the most worker processes one ``zoo sweep --workers N`` starts
# option -> (type, smallest value, largest value) of ``zoo sweep``; ``report`` takes the ones marked in REPORT_OPTIONS
OPTIONS = {"--trials": (int, 1, None), "--workers": (int, 1, MAX_WORKERS), "--worker": (int, 0, None), "--storage": (str, None, None),
           "--study": (str, None, None)}
REPORT_OPTIONS = ("--storage", "--study")


def sweepable_verbs() -> tuple[str, ...]:
    """The registered verbs whose runs can be sweep trials (those with a trial runner)."""
    return tuple(name for name in VERB_NAMES if load_verb(name).trial is not None)


def trial_runner(verb: str):
    """The :class:`zoo.sweep.TrialRunner` registered by ``zoo/cli/<verb>.py``."""
    runner = load_verb(verb).trial if verb in VERB_NAMES else None
    if runner is None:
        raise ConfigError("spec.verb", f"zoo {verb} cannot be swept; expected one of {', '.join(sweepable_verbs())}")
    return runner


def compose_for(spec, overrides: list[str]):
    """Compose the config of the spec's verb with ``overrides``; ``(cfg, choices)``."""
    return trial_runner(spec.verb).compose(list(overrides))


def parse(argv: list[str], report: bool = False) -> dict:
    """The arguments of ``zoo sweep`` (or, with ``report``, of ``zoo sweep report``) -> options."""
    allowed = REPORT_OPTIONS if report else tuple(OPTIONS)
    where = "zoo sweep report" if report else "zoo sweep"
    opts = {"spec": None, "trials": None, "workers": 1, "storage": None, "study": None, "worker": None,
            "size": "smoke", "extra": []}
    it = iter(argv)
    for a in it:
        key, _, val = a.partition("=") if a.startswith("--") else (a, "", "")
        if key in allowed:
            val = val or next(it, None)
            if val is None:
                raise UsageError(f"{key} needs a value")
            kind, low, high = OPTIONS[key]
            if kind is int:
                try:
                    val = int(val)
                except ValueError:
                    raise UsageError(f"{key} takes an integer, got {val!r}") from None
                if val < low:
                    raise UsageError(f"{key} must be >= {low}, got {val}")
                if high is not None and val > high:
                    raise UsageError(f"{key} must be <= {high}, got {val}")
            opts[key[2:]] = val
        elif a.startswith("-"):
            raise UsageError(f"unknown option {a!r} for {where}")
        elif a.startswith("size="):
            opts["size"] = a.split("=", 1)[1]
        elif "=" in a and not report:
            opts["extra"].append(a)
        elif opts["spec"] is None:
            opts["spec"] = a
        else:
            raise UsageError(f"unexpected argument {a!r} (one SPEC.yaml, then options and key=value overrides)")
    if opts["spec"] is None:
        raise UsageError("zoo sweep report needs a study: zoo sweep report NAME_or_SPEC [--storage URL] [--study NAME]" if report
                         else "zoo sweep needs a spec: zoo sweep sweeps/NAME.yaml (or zoo sweep report NAME)")
    return opts


def run(argv: list[str]) -> int:
    """``zoo sweep SPEC [options] [overrides]``, or ``zoo sweep report ...``."""
    if argv and argv[0] == "report":
        return report(argv[1:])
    opts = parse(argv)
    spec = load_spec(find_spec(opts["spec"]), size=opts["size"], extra=opts["extra"], study=opts["study"],
                     verbs=sweepable_verbs())
    if opts["trials"] is not None:
        spec.trials = opts["trials"]
    runner = trial_runner(spec.verb)
    storage_url = opts["storage"] or default_storage(spec.root, spec.study, opts["workers"])
    quiet_libraries()
    runner.compose(spec.overrides())        # a bad base/size override is refused before any trial
    for key in spec.space:                  # and so is a space key that is not in the config
        runner.compose(spec.overrides() + [f"{key}={override_value(first_value(spec, key))}"])
    if spec.sampler["type"] == "repeat":    # and so is a repeat configuration's key
        for cfg in spec.sampler["configs"]:
            runner.compose(spec.overrides() + config_overrides(cfg))
    if opts["worker"] is not None:
        res = run_worker(spec, storage_url, runner, opts["worker"])
        print(json.dumps(res))
        return 0
    study = open_study(spec, open_storage(storage_url))   # created once, before the workers join
    before = counts(study)
    print(f"study {spec.study}: {before['COMPLETE'] + before['PRUNED']} of {spec.n_target()} trials done; storage {storage_url}")
    if opts["workers"] == 1:
        run_worker(spec, storage_url, runner, 0)
    elif 2 in run_workers(argv, storage_url, opts["workers"]):
        return 2                            # a worker stopped the study and printed why
    c = counts(study)
    print(f"study {spec.study}: {c['COMPLETE']} complete, {c['PRUNED']} pruned, {c['FAIL']} failed "
          f"(target {spec.n_target()}); report: {report_command(spec, opts)}")
    try:
        best = study.best_trial
        print(f"best: trial {best.number} {spec.metric} = {best.value:.4f} {json.dumps(best.user_attrs.get('config', best.params))}")
    except ValueError:
        pass
    return 0


def report_command(spec, opts: dict) -> str:
    """The ``zoo sweep report`` command line of the study just run (its spec, size, storage, study)."""
    import shlex

    words = ["zoo", "sweep", "report", str(spec.path)]
    if opts.get("size", "smoke") != "smoke":
        words.append(f"size={opts['size']}")
    if opts.get("storage"):
        words += ["--storage", opts["storage"]]
    if opts.get("study"):
        words += ["--study", opts["study"]]
    return " ".join(shlex.quote(w) for w in words)


def report(argv: list[str]) -> int:
    """``zoo sweep report NAME_or_SPEC [--storage URL] [--study NAME] [size=...]``."""
    opts = parse(argv, report=True)
    name, storage = opts["spec"], opts["storage"]
    try:
        spec = load_spec(find_spec(name), size=opts["size"], study=opts["study"], verbs=sweepable_verbs())
    except FileNotFoundError:
        if storage is None:
            raise
        spec = None
    study_name = spec.study if spec else check_study_name(name, "study")
    root = spec.root if spec else Path("sweeps")
    study = load_study(study_name, storage or default_storage(root, study_name))
    out = write_report(study, root / "reports" / study_name, spec)
    extras = trial_runner(spec.verb).report_extras if spec is not None else None
    if extras is not None:
        extras(study, out.parent, spec)
    print(f"report: {out}")
    return 0


VERB = Verb(
    name="sweep",
    help="Optuna study of fit (or classify) runs, and its report",
    run=run,
    usage="zoo sweep SPEC.yaml [--trials N] [--workers N] [--storage URL] [--study NAME] [size=smoke|full] [KEY=VALUE ...]",
    options=f"""options:
  --trials N      target number of COMPLETE + PRUNED trials (default: the spec's trials)
  --workers N     N > 1 starts N worker processes (N <= {MAX_WORKERS}) on a journal file next to the spec;
                  SIGTERM stops them all (their trials run again on resume)
  --storage URL   sqlite:///F.db, postgresql://..., or a .journal file (default sqlite next to the spec)
  --study NAME    study name (default: the spec's study, or the file stem)
  --worker I      run as worker I of an existing study (what --workers starts)
  size=smoke|full which of the spec's sizes to use (default smoke)
  KEY=VALUE       Hydra overrides added to every trial
Rerunning a command resumes the study: only the missing trials are run.
Spec format: see the docstring of zoo/sweep/__init__.py and the files in sweeps/.""",
    subverbs={"report": "report.md and PNG plots of a study: zoo sweep report NAME_or_SPEC [--storage URL] [--study NAME]"},
    examples=("zoo sweep sweeps/gaussian_sigma.yaml --trials 20",
              "zoo sweep sweeps/gaussian_ablation.yaml --workers 2 size=full",
              "zoo sweep report sweeps/gaussian_sigma.yaml"),
)
