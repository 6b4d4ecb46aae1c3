"""``zoo VERB [options] [overrides]`` (also ``python -m zoo``): the verb registry and ``main``.

Each verb is one module ``zoo/cli/<verb>.py`` exposing ``VERB = Verb(name, help, run, ...)``
(:class:`zoo.cli.common.Verb`); :data:`VERB_NAMES` lists them in the order ``zoo --help`` shows.
``zoo --help``, ``zoo VERB --help`` and dispatch are all built from this list, and a verb's
module is imported only when that verb (or the help listing) needs it. To add a verb, write
``zoo/cli/<verb>.py`` and add its name here.
"""
from __future__ import annotations

import importlib
import sys

from zoo.cli.common import UsageError, Verb, error_line, quote_path_overrides, run_verb, verb_help
from zoo.runs import CONFIG_DIR, compose

__all__ = ["VERB_NAMES", "load_verb", "verbs", "usage", "main", "compose", "CONFIG_DIR", "UsageError", "Verb"]

VERB_NAMES: tuple[str, ...] = ("fit", "test", "predict", "export", "import", "models", "data", "sweep", "classify", "plan",
                               "simulate", "tog", "repro")


def load_verb(name: str) -> Verb:
    """The :class:`Verb` of ``zoo/cli/<name>.py`` (imported on first use)."""
    if name not in VERB_NAMES:
        raise KeyError(f"unknown verb {name!r}; expected one of: {', '.join(VERB_NAMES)}")
    verb = importlib.import_module(f"zoo.cli.{name}").VERB
    if verb.name != name:
        raise RuntimeError(f"zoo/cli/{name}.py registers the verb {verb.name!r}, not {name!r}")
    return verb


def verbs() -> list[Verb]:
    """Every registered verb, in the order of :data:`VERB_NAMES`."""
    return [load_verb(name) for name in VERB_NAMES]


def usage() -> str:
    """What ``zoo --help`` (and ``zoo`` alone) prints: one line per registered verb."""
    rows = verbs()
    width = max(len(v.name) for v in rows)
    lines = ["usage: zoo VERB [--cfg job] [KEY=VALUE ...]    (zoo VERB --help: that verb's keys and examples)", "", "verbs:"]
    lines += [f"  {v.name:<{width}}  {v.help}" for v in rows]
    lines += ["", "Overrides are Hydra syntax (model=ggcnn2 trainer.max_epochs=3 +foo=1); `--cfg job` prints the composed config."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """The ``zoo`` console script; returns the exit status (2 for a user's mistake, one line on stderr)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        if len(argv) > 1 and argv[0] == "help" and argv[1] in VERB_NAMES:
            print(verb_help(load_verb(argv[1])))
        else:
            print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in VERB_NAMES:
        print(f"zoo: error: unknown verb {name!r}; expected one of: {', '.join(VERB_NAMES)}", file=sys.stderr)
        return 2
    verb = load_verb(name)
    if any(a in ("-h", "--help") for a in rest):
        print(verb_help(verb))
        return 0
    if name != "data":                      # every other verb takes Hydra overrides
        try:
            rest = quote_path_overrides(rest)
        except UsageError as exc:
            print(error_line(name, exc), file=sys.stderr)
            return 2
    return run_verb(verb, rest)
