"""Sweep specs: parsing and validation (:func:`load_spec`), and the trial parameters they define."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from zoo.errors import ConfigError
from zoo.moved import moved
from zoo.sweep.plugins import claim_examples, claim_thread

__all__ = ["Spec", "load_spec", "check_study_name", "find_spec", "trial_overrides", "override_value", "hydra_quote", "first_value",
           "config_overrides", "repeat_distributions", "repeat_points", "FIELDS", "PARAM_TYPES", "SAMPLERS", "PRUNERS"]

FIELDS = ("study", "description", "base", "space", "metric", "direction", "sampler", "pruner", "trials", "sizes", "verb",
          "test", "claims", "reuse")
PARAM_TYPES = ("float", "int", "categorical")
PARAM_FIELDS = {"type", "low", "high", "log", "step", "choices"}
SAMPLERS = ("tpe", "grid", "repeat", "random")
PRUNERS = ("median", "threshold", "none")
MAX_GRID = 100_000          # the most points a grid sampler's search space may have


def _err(field_: str, msg: str) -> ConfigError:
    return ConfigError(f"spec.{field_}", msg)


@dataclass
class Spec:
    path: Path
    study: str
    base: list[str]
    space: dict
    metric: str
    direction: str
    sampler: dict
    pruner: dict
    trials: int
    sizes: dict
    size: str = "smoke"
    extra: list[str] = field(default_factory=list)
    verb: str = "fit"
    test: bool = False
    claims: list[dict] = field(default_factory=list)
    reuse: list[str] = field(default_factory=list)

    @property
    def root(self) -> Path:
        return self.path.parent

    def overrides(self) -> list[str]:
        return list(self.base) + list(self.sizes.get(self.size, [])) + list(self.extra) + self.test_overrides()

    def test_overrides(self) -> list[str]:
        """``test: true``: every trial then tests its best checkpoint, chosen on validation by the
        spec's metric and direction (``zoo fit test_best=true``: ``test_items.csv`` per run)."""
        if not self.test:
            return []
        return ["test_best=true", f"monitor.metric={self.metric}", f"monitor.mode={'max' if self.direction == 'maximize' else 'min'}"]

    def config_names(self) -> list[str]:
        """The name of each configuration of a repeat sampler (its ``name`` key, else ``config I``)."""
        return [str(c.get("name", f"config {i}")) for i, c in enumerate(self.sampler.get("configs") or [])]

    def grid(self) -> dict | None:
        """The search space of a grid/repeat sampler (param -> list of values); ``None`` for TPE."""
        kind = self.sampler["type"]
        if kind == "repeat":
            return {"config": list(range(len(self.sampler["configs"]))), "seed": list(self.sampler["seeds"])}
        if kind != "grid":
            return None
        out = {}
        for key, p in self.space.items():
            if p["type"] == "categorical":
                out[key] = list(p["choices"])
            else:
                step, n = p["step"], _grid_len(p)
                vals = [p["low"] + i * step for i in range(n)]
                out[key] = [int(v) for v in vals] if p["type"] == "int" else [float(v) for v in vals]
        return out

    def n_target(self) -> int:
        grid = self.grid()
        if grid is None:
            return self.trials
        size = 1
        for v in grid.values():
            size *= len(v)
        return min(self.trials, size)


def _grid_len(p: dict) -> int:
    """The number of grid points of a numeric parameter with a step (``MAX_GRID + 1`` for any more)."""
    q = (p["high"] - p["low"]) / p["step"]
    return int(math.floor(q + 1e-9)) + 1 if math.isfinite(q) and q < MAX_GRID else MAX_GRID + 1


def _n_values(p: dict) -> int:
    return len(p["choices"]) if p["type"] == "categorical" else _grid_len(p)


def _check_grid(space: dict) -> None:
    """A grid's size is bounded (``MAX_GRID``): it is listed in memory, point by point."""
    total = 1
    for k, p in space.items():
        n = _n_values(p)
        if n > MAX_GRID and p["type"] == "categorical":
            raise _err(f"space.{k}.choices", f"has {n} choices, more than a grid holds ({MAX_GRID})")
        if n > MAX_GRID:
            raise _err(f"space.{k}.step", f"gives more than {MAX_GRID} grid points ({p['low']} to {p['high']} by {p['step']}); "
                                          f"take a larger step")
        total *= n
    if total > MAX_GRID:
        raise _err("space", f"the grid has {total} points ({' x '.join(str(_n_values(p)) for p in space.values())}), "
                            f"more than {MAX_GRID}; take fewer values")


def _check_param(key: str, p) -> dict:
    where = f"space.{key}"
    if not isinstance(p, dict):
        raise _err(where, f"expected a mapping such as {{type: float, low: 0.1, high: 1.0}}, got {p!r}")
    unknown = set(p) - PARAM_FIELDS
    if unknown:
        raise _err(f"{where}.{sorted(unknown)[0]}", f"unknown field; expected one of {', '.join(sorted(PARAM_FIELDS))}")
    kind = p.get("type")
    if kind not in PARAM_TYPES:
        raise _err(f"{where}.type", f"expected one of {', '.join(PARAM_TYPES)}, got {kind!r}")
    p = dict(p)
    if kind == "categorical":
        choices = p.get("choices")
        if not isinstance(choices, list) or not choices:
            raise _err(f"{where}.choices", "expected a non-empty list")
        for c in choices:
            if not (c is None or isinstance(c, (bool, int, float, str))):
                raise _err(f"{where}.choices", f"choices must be numbers, strings or booleans, got {c!r}")
        return p
    for b in ("low", "high"):
        if not isinstance(p.get(b), (int, float)) or isinstance(p.get(b), bool) or not math.isfinite(p[b]):
            raise _err(f"{where}.{b}", f"expected a finite number, got {p.get(b)!r}")
    if p["low"] > p["high"]:
        raise _err(f"{where}.low", f"low ({p['low']}) > high ({p['high']})")
    if not math.isfinite(p["high"] - p["low"]):
        raise _err(f"{where}.high", f"the range {p['low']} to {p['high']} is too wide to compute with (high - low overflows)")
    p["log"] = bool(p.get("log", False))
    if p["log"] and p["low"] <= 0:
        raise _err(f"{where}.low", f"log scale needs low > 0, got {p['low']}")
    if p.get("step") is not None:
        if not isinstance(p["step"], (int, float)) or isinstance(p["step"], bool) or not 0 < p["step"] < math.inf:
            raise _err(f"{where}.step", f"expected a positive number, got {p['step']!r}")
        if kind == "int" and int(p["step"]) != p["step"]:
            raise _err(f"{where}.step", f"an int parameter's step must be a positive integer, got {p['step']!r}")
        if p["log"]:
            raise _err(f"{where}.step", "step and log cannot be combined")
    if kind == "int":
        for b in ("low", "high"):
            if int(p[b]) != p[b]:
                raise _err(f"{where}.{b}", f"int parameter needs an integer, got {p[b]}")
            p[b] = int(p[b])
        p["step"] = int(p.get("step") or 1)
    return p


def check_study_name(name, key: str = "spec.study") -> str:
    """``name`` if it is a study name (letters, digits, '_', '-', '.', not only dots: it names a folder
    under the spec's ``runs/`` and ``reports/``, so it can never leave them), else ``ConfigError(key, ...)``."""
    if not isinstance(name, str) or not name.replace("-", "_").replace(".", "_").isidentifier() or not name.strip("."):
        raise ConfigError(key, f"expected a name of letters, digits, '_', '-' or '.' (not only dots), got {name!r}")
    return name


def _overrides(value, where: str) -> list[str]:
    if value is None:
        return []
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise _err(where, f"expected a list of Hydra overrides such as [model=ggcnn], got {value!r}")
    return list(value)


def load_spec(path: str | Path, size: str = "smoke", extra: list[str] | None = None, study: str | None = None,
              verbs: tuple[str, ...] | None = None) -> Spec:
    """Read and validate a spec; every problem is a ``ConfigError('spec.<field>', ...)``.

    ``verbs`` are the verbs whose runs can be trials (``zoo sweep`` passes those of the CLI
    registry that have a trial runner); ``None`` accepts any verb name.
    """
    import yaml

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"sweep spec not found: {path}")
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError(f"spec ({path})", f"not valid YAML: {str(exc).splitlines()[0]}") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"spec ({path})", "expected a mapping of fields")
    unknown = [k for k in raw if k not in FIELDS]
    if unknown:
        raise _err(str(unknown[0]), f"unknown field; expected one of {', '.join(FIELDS)}")
    name = study or raw.get("study") or path.stem
    check_study_name(name, "spec.study")
    sampler = raw.get("sampler") or {"type": "tpe", "seed": 0}
    if not isinstance(sampler, dict) or sampler.get("type") not in SAMPLERS:
        got = sampler.get("type") if isinstance(sampler, dict) else sampler
        raise _err("sampler.type", f"expected one of {', '.join(SAMPLERS)}, got {got!r}")
    seed = sampler.get("seed")
    if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool)):
        raise _err("sampler.seed", f"expected an integer (or null for an unseeded sampler), got {seed!r}")
    space_raw = raw.get("space") or {}
    if not isinstance(space_raw, dict):
        raise _err("space", f"expected a mapping of config key -> distribution, got {space_raw!r}")
    if sampler["type"] != "repeat" and not space_raw:
        raise _err("space", "is empty; name at least one config key to search")
    space = {str(k): _check_param(str(k), v) for k, v in space_raw.items()}
    if sampler["type"] == "grid":
        for k, p in space.items():
            if p["type"] == "float" and p.get("step") is None:
                raise _err(f"space.{k}", "a grid needs categorical choices or a step for float parameters")
        _check_grid(space)
    if sampler["type"] == "repeat":
        configs, seeds = sampler.get("configs"), sampler.get("seeds")
        if not isinstance(configs, list) or not configs or not all(isinstance(c, dict) for c in configs):
            raise _err("sampler.configs", "expected a non-empty list of {config key: value} mappings")
        if not isinstance(seeds, list) or not seeds or not all(isinstance(s, int) for s in seeds):
            raise _err("sampler.seeds", "expected a non-empty list of integer seeds")
        if len(set(seeds)) != len(seeds):
            raise _err("sampler.seeds", f"has repeated seeds: {seeds}")
        names = [c["name"] for c in configs if "name" in c]
        for i, c in enumerate(configs):
            if "name" in c and (not isinstance(c["name"], str) or not c["name"]):
                raise _err(f"sampler.configs[{i}].name", f"expected a non-empty string, got {c['name']!r}")
        if len(set(names)) != len(names):
            raise _err("sampler.configs", f"has repeated names: {sorted(n for n in names if names.count(n) > 1)[0]!r}")
    metric = raw.get("metric", "val/acc")
    if not isinstance(metric, str) or not metric:
        raise _err("metric", f"expected a logged metric name such as val/acc, got {metric!r}")
    direction = raw.get("direction", "maximize")
    if direction not in ("maximize", "minimize"):
        raise _err("direction", f"expected maximize or minimize, got {direction!r}")
    pruner = raw.get("pruner") or {"type": "median"}
    if not isinstance(pruner, dict) or pruner.get("type", "median") not in PRUNERS:
        got = pruner.get("type") if isinstance(pruner, dict) else pruner
        raise _err("pruner.type", f"expected one of {', '.join(PRUNERS)}, got {got!r}")
    pruner = {"type": "median", **pruner}
    if pruner["type"] == "threshold" and pruner.get("lower") is None and pruner.get("upper") is None:
        raise _err("pruner", "a threshold pruner needs lower and/or upper")
    trials = raw.get("trials", 10)
    if not isinstance(trials, int) or isinstance(trials, bool) or trials < 1:
        raise _err("trials", f"expected an integer >= 1, got {trials!r}")
    sizes = raw.get("sizes") or {}
    if not isinstance(sizes, dict):
        raise _err("sizes", "expected a mapping such as {smoke: [...], full: [...]}")
    sizes = {str(k): _overrides(v, f"sizes.{k}") for k, v in sizes.items()}
    if sizes and size not in sizes:
        raise _err("sizes", f"no size {size!r}; available: {', '.join(sizes)}")
    verb = raw.get("verb", "fit")
    if not isinstance(verb, str) or (verbs is not None and verb not in verbs):
        raise _err("verb", f"expected one of {', '.join(verbs or ('a verb name',))}, got {verb!r}")
    test = raw.get("test", False)
    if not isinstance(test, bool):
        raise _err("test", f"expected true or false, got {test!r}")
    if test and verb != "fit":
        raise _err("test", f"testing each trial's best checkpoint is for verb fit, the spec's verb is {verb!r}")
    claims = _check_claims(raw.get("claims"), sampler)
    reuse = raw.get("reuse") or []
    if not isinstance(reuse, list) or not all(isinstance(r, str) and r for r in reuse):
        raise _err("reuse", f"expected a list of study names whose identical complete trials stand for this study's, got {reuse!r}")
    if name in reuse:
        raise _err("reuse", f"names the study itself ({name!r})")
    return Spec(path=path, study=name, base=_overrides(raw.get("base"), "base"), space=space, metric=metric,
                direction=direction, sampler=dict(sampler), pruner=pruner, trials=trials, sizes=sizes, size=size,
                extra=list(extra or []), verb=verb, test=test, claims=claims, reuse=list(reuse))


CLAIM_FIELDS = ("name", "a", "b", "metric", "margin")
#: names that moved to the thread report plug-ins (zoo.sweep.plugins), found here for one release
MOVED = {"TOG_CLAIM_METRICS": ("zoo.tog.report", "MAP_METRICS"), "test_column": ("zoo.planar.report", "test_column")}


def __getattr__(name: str):
    return moved(__name__, MOVED, name)


def _check_claims(raw, sampler: dict) -> list[dict]:
    """``claims: [{name, a, b, metric}]``: configuration ``a`` beats ``b`` on a test metric, one that a
    thread's report plug-in tests (:func:`zoo.sweep.plugins.claim_thread`: for planar grasp detection
    ``iou_0.25`` or a test_items column such as ``acc_iou25`` / ``acc_iou25_ang15``, for task-oriented
    grasping ``instance_map``, ``class_map``, ``task_map`` or their ``_stage2`` / ``_all`` variants); ``a``
    and ``b`` are names of the repeat sampler's configurations. The report tests each on the same test
    images (instances). ``margin`` (optional, >= 0, in the metric's units) turns the claim into
    ``a >= b - margin`` (``a`` at most ``margin`` worse than ``b``)."""
    if raw is None:
        return []
    if not isinstance(raw, list) or not all(isinstance(c, dict) for c in raw):
        raise _err("claims", "expected a list of {name, a, b, metric} mappings")
    if sampler["type"] != "repeat":
        raise _err("claims", "compare named configurations, which a repeat sampler's configs give (name: ...)")
    names = {c.get("name") for c in sampler["configs"]}
    out = []
    for i, c in enumerate(raw):
        unknown = set(c) - set(CLAIM_FIELDS)
        if unknown:
            raise _err(f"claims[{i}].{sorted(unknown)[0]}", f"unknown field; expected one of {', '.join(CLAIM_FIELDS)}")
        for k in ("a", "b"):
            if c.get(k) not in names or c.get(k) is None:
                raise _err(f"claims[{i}].{k}", f"expected the name of a configuration ({', '.join(sorted(n for n in names if n))}), "
                                               f"got {c.get(k)!r}")
        if c["a"] == c["b"]:
            raise _err(f"claims[{i}]", f"compares {c['a']!r} with itself")
        metric = c.get("metric", "iou_0.25")
        if not isinstance(metric, str) or claim_thread(metric) is None:
            examples = claim_examples()
            such = ", ".join(examples[:-1]) + f" or {examples[-1]}" if len(examples) > 1 else "".join(examples)
            raise _err(f"claims[{i}].metric", f"expected a test metric such as {such}, got {metric!r}")
        margin = c.get("margin")
        if margin is not None and (isinstance(margin, bool) or not isinstance(margin, (int, float)) or not 0 <= margin < math.inf):
            raise _err(f"claims[{i}].margin", f"expected a number >= 0 (a ≥ b − margin), got {margin!r}")
        claim = {"name": str(c.get("name") or f"{c['a']} vs {c['b']}"), "a": c["a"], "b": c["b"], "metric": metric}
        if margin is not None:
            claim["margin"] = float(margin)
        out.append(claim)
    return out


def config_overrides(config: dict) -> list[str]:
    """A repeat configuration as overrides (its ``name`` is a label, not a config key)."""
    return [f"{k}={override_value(v)}" for k, v in config.items() if k != "name"]


def override_value(v) -> str:
    """A value as a Hydra override writes it."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if v is None:
        return "null"
    if isinstance(v, float):
        return repr(v)
    return str(v)


def hydra_quote(text: str) -> str:
    """``text`` as a quoted Hydra override value, read back as exactly ``text`` (any character,
    quotes and backslashes included): Hydra's quoted strings escape a quote, and the backslashes
    just before one, with a backslash."""
    import re

    body = re.sub(r"(\\*)'", lambda m: m.group(1) * 2 + "\\'", text)
    body = re.sub(r"(\\+)$", lambda m: m.group(1) * 2, body)
    return f"'{body}'"


def trial_overrides(spec: Spec, trial) -> tuple[list[str], dict]:
    """Suggest the trial's parameters; returns ``(overrides, params as config key -> value)``."""
    kind = spec.sampler["type"]
    grid = spec.grid()
    if kind == "repeat":
        dists = repeat_distributions(spec, trial.study.get_trials(deepcopy=False))
        i, seed = (_suggest(trial, key, dists[key]) for key in ("config", "seed"))
        params = dict(spec.sampler["configs"][i])
        return config_overrides(params) + [f"seed={seed}"], {**params, "seed": seed}
    params = {}
    for key, p in spec.space.items():
        if grid is not None:
            params[key] = trial.suggest_categorical(key, grid[key])
        elif p["type"] == "categorical":
            params[key] = trial.suggest_categorical(key, p["choices"])
        elif p["type"] == "int":
            params[key] = trial.suggest_int(key, p["low"], p["high"], step=p["step"], log=p["log"])
        else:
            params[key] = trial.suggest_float(key, float(p["low"]), float(p["high"]), step=p.get("step"), log=p["log"])
    return [f"{k}={override_value(v)}" for k, v in params.items()], params


def repeat_distributions(spec: Spec, trials) -> dict:
    """The distributions a repeat study records its ``config`` (index into the spec's configs) and
    ``seed`` parameters with. Optuna ties a parameter's distribution to the first trial that recorded
    it and refuses a categorical whose choices change, so they are integer ranges (any range may
    follow any other): seeds and configurations may be added to the spec and the study resumed. A
    study recorded by an earlier GraspZoo holds categoricals; it goes on with them while the spec's
    values are among their choices, else ``ConfigError('spec.sampler.seeds' / '...configs')``."""
    from optuna.distributions import CategoricalDistribution, IntDistribution

    out = {}
    for key, values in spec.grid().items():
        prior = next((t.distributions[key] for t in trials if key in t.distributions), None)
        if isinstance(prior, CategoricalDistribution):
            new = [v for v in values if v not in prior.choices]
            if new:
                field_ = "seeds" if key == "seed" else "configs"
                what = f"seeds {new}" if key == "seed" else f"configurations {[spec.config_names()[v] for v in new]}"
                raise _err(f"sampler.{field_}", f"study {spec.study!r} was recorded by an earlier GraspZoo with its {key}s as fixed "
                                                f"choices {list(prior.choices)}; it cannot take {what}: run them as a new study "
                                                f"with `reuse: [{spec.study}]` (its trials are reused, the new ones run)")
            out[key] = prior
        else:
            lo, hi = min(values), max(values)
            if isinstance(prior, IntDistribution):
                lo, hi = min(lo, prior.low), max(hi, prior.high)
            out[key] = IntDistribution(lo, hi)
    return out


def _suggest(trial, key: str, dist):
    from optuna.distributions import CategoricalDistribution

    if isinstance(dist, CategoricalDistribution):
        return trial.suggest_categorical(key, dist.choices)
    return trial.suggest_int(key, dist.low, dist.high)


def repeat_points(spec: Spec) -> list[dict]:
    """A repeat study's points, ``{"config": index, "seed": seed}``, seed by seed (every configuration
    at the first seed, then at the next, ...)."""
    grid = spec.grid()
    return [{"config": i, "seed": s} for s in grid["seed"] for i in grid["config"]]


def first_value(spec: Spec, key: str):
    """A value of the space's parameter ``key`` (to check that the key composes)."""
    p = spec.space[key]
    return p["choices"][0] if p["type"] == "categorical" else p["low"]



def find_spec(name: str) -> Path:
    """A spec path, or the name of a spec in ``./sweeps/`` or the repository's ``sweeps/``."""
    p = Path(name)
    if p.suffix in (".yaml", ".yml"):
        return p
    for root in (Path("sweeps"), Path(__file__).resolve().parents[2] / "sweeps"):
        if (root / f"{name}.yaml").is_file():
            return root / f"{name}.yaml"
    raise FileNotFoundError(f"no sweep spec {name!r} (looked for sweeps/{name}.yaml)")
