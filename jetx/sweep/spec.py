"""Sweep specs: a small TOML file naming tasks, models, seeds and the settings to vary.

Example (the paper's sensitivity study is ``sweeps/sensitivity.toml``)::

    [sweep]
    name = "sensitivity"            # identifies the sweep; an output folder holds one sweep
    description = "Figure 6"        # optional, free text
    tasks = ["follow", "chase", "land"]
    models = ["nn", "tree"]         # tree (0-1 splits), tree-var, tree-var-01, tree-jetx, nn, oracle
    seeds = 5                       # 5 -> seeds 0..4, or an explicit list [0, 3, 7]
    eval_rollouts = 100             # `jetx eval` episodes per run (ORR)
    mode = "one-at-a-time"          # or "grid" (the full cartesian product of [vary])

    [base]                          # settings shared by every run (unset: `TrainConfig`'s paper defaults)
    episodes = 200
    prefs = 1000

    [vary]                          # each list is swept
    prefs = [250, 500, 2000]
    error_rate = [0.1, 0.2, 0.3, 0.4, 0.45]
    gamma = [0.98, 0.95, 0.9, 0.8]

Settings in ``[base]`` and ``[vary]`` are the fields of `jetx.trainer.loop.config.TrainConfig` (``episodes``,
``prefs``, ``beta``, ``gamma``, ``epsilon``, ``alpha``, ``max_leaves``, the planner and reference settings,
``dynamics``) plus ``error_rate``: a target oracle mistake rate that the runner turns into a Bradley-Terry
temperature beta per task, calibrated on the task's evaluation dataset as the paper did (``0`` means
beta = 0). ``dynamics`` may contain ``{task}`` and a relative path is taken from the spec file's folder.
``torch_threads`` is fixed to 1: a sweep runs one single-threaded run per core.

``one-at-a-time`` (the paper's design) runs the base point plus, for each varied setting, each of its
values with everything else at base; the base point is shared, so it is run once. Runs are named
``TASK-MODEL-sSEED`` plus ``-SETTINGvalue`` for every setting that differs from base, e.g.
``chase-nn-s3-error_rate0.2``.
"""

from __future__ import annotations

import itertools
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from jetx.errors import JetxError
from jetx.limits import MAX_ROLLOUTS

SWEEP_KEYS = ("name", "description", "tasks", "models", "seeds", "eval_rollouts", "mode")
MODES = ("one-at-a-time", "grid")
TOP_TABLES = ("sweep", "base", "vary")
FIXED_KEYS = ("task", "model", "seed")  # set by the grid, not by [base]/[vary]


def _train_fields() -> dict[str, Any]:
    """TrainConfig field name -> default (read live, so new loop settings become sweepable)."""
    from jetx.trainer.loop.config import TrainConfig

    return {f.name: getattr(TrainConfig(), f.name) for f in fields(TrainConfig)}


def _field_kind(key: str) -> type:
    """The value type of a TrainConfig field: its default's, or for a None default its annotation's
    (``float | None`` -> float; str otherwise)."""
    from jetx.trainer.loop.config import TrainConfig

    default = _train_fields()[key]
    if default is not None:
        return type(default)
    annotation = str(next(f.type for f in fields(TrainConfig) if f.name == key))
    return {"float": float, "int": int}.get(annotation.split("|")[0].strip(), str)


def setting_names() -> list[str]:
    """Settings a spec may put in [base] and [vary]."""
    names = [n for n in _train_fields() if n not in FIXED_KEYS and n != "torch_threads"]
    return names + ["error_rate"]


def format_value(value: Any) -> str:
    """A setting value as it appears in run names and tables: 1000, 0.45, 1e-05."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    return str(value)


@dataclass(frozen=True)
class RunPlan:
    """One run of a sweep (before oracle noise is calibrated).

    Attributes:
        name: folder name under ``OUT/runs``.
        task, model, seed: the grid coordinates.
        settings: TrainConfig settings other than task, model and seed (beta left out when error_rate
            asks for calibration).
        error_rate: target oracle mistake rate, or None when beta is given directly.
        point: the value of every varied setting for this run (what the reports group by).
    """

    name: str
    task: str
    model: str
    seed: int
    settings: dict[str, Any]
    error_rate: float | None
    point: dict[str, Any] = field(default_factory=dict)

    @property
    def needs_calibration(self) -> bool:
        """Whether beta comes from a target error rate > 0."""
        return self.error_rate is not None and self.error_rate > 0

    def config(self, beta: float | None = None) -> Any:
        """The run's `TrainConfig` (beta: the calibrated temperature, for runs that need one)."""
        from jetx.trainer.loop.config import TrainConfig

        settings = dict(self.settings)
        if self.error_rate is not None:
            settings["beta"] = 0.0 if self.error_rate == 0 else float(beta if beta is not None else 1.0)
        return TrainConfig(task=self.task, model=self.model, seed=self.seed, torch_threads=1, **settings)


@dataclass(frozen=True)
class SweepSpec:
    """A parsed sweep spec (see the module docstring)."""

    name: str
    description: str
    tasks: tuple[str, ...]
    models: tuple[str, ...]
    seeds: tuple[int, ...]
    eval_rollouts: int
    mode: str
    base: dict[str, Any]
    vary: dict[str, tuple[Any, ...]]
    source: str = "<spec>"

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able form (kept in the sweep folder's manifest)."""
        return {"name": self.name, "description": self.description, "tasks": list(self.tasks),
                "models": list(self.models), "seeds": list(self.seeds), "eval_rollouts": self.eval_rollouts,
                "mode": self.mode, "base": dict(self.base), "vary": {k: list(v) for k, v in self.vary.items()}}

    def base_value(self, key: str) -> Any:
        """The base value of a setting: [base], else TrainConfig's default (error_rate: 0 if varied, else None)."""
        if key in self.base:
            return self.base[key]
        if key == "error_rate":  # only in play when the spec names it (beta and error_rate exclude each other)
            return 0.0 if "error_rate" in self.vary else None
        return _train_fields()[key]

    def plans(self) -> list[RunPlan]:
        """Every run of the sweep, in grid order (tasks, then models, then points, then seeds)."""
        points = self._points()
        out: list[RunPlan] = []
        seen: set[str] = set()
        for task, model, point, seed in itertools.product(self.tasks, self.models, points, self.seeds):
            plan = self._plan(task, model, seed, point)
            if plan.name in seen:  # a shared base point (one-at-a-time) is run once
                continue
            seen.add(plan.name)
            out.append(plan)
        return out

    def _points(self) -> list[dict[str, Any]]:
        keys = list(self.vary)
        if not keys:
            return [{}]
        if self.mode == "grid":
            return [dict(zip(keys, combo)) for combo in itertools.product(*(self.vary[k] for k in keys))]
        points = [{k: self.base_value(k) for k in keys}]
        for k in keys:
            for v in self.vary[k]:
                points.append({**{j: self.base_value(j) for j in keys}, k: v})
        return points

    def _plan(self, task: str, model: str, seed: int, point: dict[str, Any]) -> RunPlan:
        values = {**self.base, **point}
        error_rate = values.pop("error_rate", self.base_value("error_rate"))
        if error_rate is not None:
            values.pop("beta", None)
        if isinstance(values.get("dynamics"), str):
            values["dynamics"] = _resolve_path(values["dynamics"].replace("{task}", task), self.source)
        parts = [f"{task}-{model}-s{seed}"]
        for k in self.vary:
            v = point.get(k, self.base_value(k))
            if not same_value(v, self.base_value(k)):
                parts.append(f"{k}{format_value(v)}")
        full_point = {k: point.get(k, self.base_value(k)) for k in self.vary}
        return RunPlan("-".join(parts), task, model, seed, values, error_rate, full_point)


def same_value(a: Any, b: Any) -> bool:
    """Whether two setting values are the same (numbers to a relative 1e-9, None only equal to None)."""
    if a is None or b is None:
        return a is b
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-15)
    return a == b


def _resolve_path(path: str, source: str) -> str:
    p = Path(path).expanduser()
    if not p.is_absolute() and source not in ("<spec>", ""):
        p = Path(source).resolve().parent / p
    return str(p)


def _check_table(where: str, table: Any, name: str) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise JetxError(f"{where}: [{name}] must be a table")
    return table


def _check_seeds(where: str, seeds: Any) -> tuple[int, ...]:
    if isinstance(seeds, bool):
        raise JetxError(f"{where}: [sweep] seeds must be a count or a list of seeds, got {seeds!r}")
    if isinstance(seeds, int):
        if seeds < 0:
            raise JetxError(f"{where}: [sweep] seeds must be >= 0, got {seeds}")
        return tuple(range(seeds))
    if isinstance(seeds, list) and all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        if len(set(seeds)) != len(seeds):
            raise JetxError(f"{where}: [sweep] seeds repeats a seed: {seeds}")
        if any(s < 0 or s >= 2**32 for s in seeds):
            raise JetxError(f"{where}: [sweep] seeds must lie in [0, 2**32), got {seeds}")
        return tuple(seeds)
    raise JetxError(f"{where}: [sweep] seeds must be a count or a list of integers, got {seeds!r}")


def _check_names(where: str, key: str, values: Any, valid: tuple[str, ...], what: str) -> tuple[str, ...]:
    if not isinstance(values, list) or not all(isinstance(v, str) for v in values):
        raise JetxError(f"{where}: [sweep] {key} must be a list of {what} names, got {values!r}")
    for v in values:
        if v not in valid:
            raise JetxError(f"{where}: [sweep] {key}: unknown {what} {v!r}; {what}s are: {', '.join(valid)}")
    if len(set(values)) != len(values):
        raise JetxError(f"{where}: [sweep] {key} repeats a {what}: {values}")
    return tuple(values)


def _check_setting(where: str, table: str, key: str, value: Any) -> Any:
    """Type-check one [base]/[vary] value (ranges are checked by TrainConfig on the expanded runs)."""
    if key == "torch_threads":
        raise JetxError(f"{where}: [{table}] torch_threads is fixed to 1 in sweeps (one single-threaded run per core)")
    if key in FIXED_KEYS:
        raise JetxError(f"{where}: [{table}] {key} is set by [sweep] {key}s, not by [{table}]")
    names = setting_names()
    if key not in names:
        raise JetxError(f"{where}: unknown key {key!r} in [{table}]; settings are: {', '.join(names)}")
    if key == "error_rate":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise JetxError(f"{where}: [{table}] error_rate must be a number, got {value!r}")
        value = float(value)
        if not (value == 0.0 or 0.0 < value < 0.5):
            raise JetxError(f"{where}: [{table}] error_rate must be 0 or lie in (0, 0.5), got {value}")
        return value
    kind = _field_kind(key)
    if kind is bool:
        ok = isinstance(value, bool)
    elif kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif kind is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        value = float(value) if ok else value
    else:  # str | None fields: dynamics, return_sign
        ok = isinstance(value, str)
    if not ok:
        raise JetxError(f"{where}: [{table}] {key} must be of type {kind.__name__}, got {value!r}")
    return value


def parse_spec(data: dict[str, Any], source: str = "<spec>") -> SweepSpec:
    """A `SweepSpec` from the TOML's decoded tables; JetxError (naming `source` and the key) if bad."""
    from jetx.trainer.flight.task_names import TASKS
    from jetx.trainer.loop.config import MODELS

    where = source
    for key in data:
        if key not in TOP_TABLES:
            raise JetxError(f"{where}: unknown table [{key}]; tables are: {', '.join(TOP_TABLES)}")
    if "sweep" not in data:
        raise JetxError(f"{where}: missing table [sweep] (name, tasks, models, seeds)")
    sw = _check_table(where, data["sweep"], "sweep")
    for key in sw:
        if key not in SWEEP_KEYS:
            raise JetxError(f"{where}: unknown key {key!r} in [sweep]; keys are: {', '.join(SWEEP_KEYS)}")
    for key in ("name", "tasks", "models", "seeds"):
        if key not in sw:
            raise JetxError(f"{where}: [sweep] needs {key!r}")
    name = sw["name"]
    if not isinstance(name, str) or not name.strip() or any(c in name for c in "/\\\n"):
        raise JetxError(f"{where}: [sweep] name must be a non-empty single-line string without slashes")
    description = sw.get("description", "")
    if not isinstance(description, str):
        raise JetxError(f"{where}: [sweep] description must be a string")
    tasks = _check_names(where, "tasks", sw["tasks"], TASKS, "task")
    models = _check_names(where, "models", sw["models"], MODELS, "model")
    seeds = _check_seeds(where, sw["seeds"])
    eval_rollouts = sw.get("eval_rollouts", 100)
    if isinstance(eval_rollouts, bool) or not isinstance(eval_rollouts, int) or not 1 <= eval_rollouts <= MAX_ROLLOUTS:
        raise JetxError(f"{where}: [sweep] eval_rollouts must be an integer in 1..{MAX_ROLLOUTS}, got {eval_rollouts!r}")
    mode = sw.get("mode", "one-at-a-time")
    if mode not in MODES:
        raise JetxError(f"{where}: [sweep] mode must be one of {', '.join(MODES)}, got {mode!r}")
    base = {k: _check_setting(where, "base", k, v)
            for k, v in _check_table(where, data.get("base", {}), "base").items()}
    vary: dict[str, tuple[Any, ...]] = {}
    for k, vals in _check_table(where, data.get("vary", {}), "vary").items():
        if not isinstance(vals, list):
            raise JetxError(f"{where}: [vary] {k} must be a list of values, got {vals!r}")
        if not vals:
            raise JetxError(f"{where}: the grid is empty: [vary] {k} is an empty list")
        vary[k] = tuple(_check_setting(where, "vary", k, v) for v in vals)
        if len(set(map(format_value, vary[k]))) != len(vary[k]):
            raise JetxError(f"{where}: [vary] {k} repeats a value: {vals}")
    for key, what in (("tasks", tasks), ("models", models), ("seeds", seeds)):
        if not what:
            raise JetxError(f"{where}: the grid is empty: [sweep] {key} is empty")
    noise_keys = {"beta", "error_rate"} & (set(base) | set(vary))
    if len(noise_keys) == 2:
        raise JetxError(f"{where}: give the oracle noise as beta or as error_rate, not both")
    spec = SweepSpec(name.strip(), description, tasks, models, seeds, eval_rollouts, mode, base, vary, source)
    _validate_runs(spec, where)
    return spec


def _validate_runs(spec: SweepSpec, where: str) -> None:
    """Build every run's TrainConfig once so a bad value fails before anything is flown."""
    for plan in spec.plans():
        try:
            cfg = plan.config(beta=1.0)
        except JetxError as exc:
            raise JetxError(f"{where}: run {plan.name}: {exc}") from None
        if plan.needs_calibration and not cfg.epsilon < float(plan.error_rate or 0) < 0.5:
            raise JetxError(f"{where}: run {plan.name}: error_rate {plan.error_rate} must exceed epsilon "
                            f"{cfg.epsilon} (the mistake flips alone already give that rate)")
        if plan.error_rate == 0 and cfg.epsilon > 0:
            raise JetxError(f"{where}: run {plan.name}: error_rate 0 is impossible with epsilon {cfg.epsilon}")


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check a sweep spec file."""
    path = Path(path)
    if not path.is_file():
        raise JetxError(f"{path}: no such sweep spec file")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise JetxError(f"{path}: not a text file") from None
    except tomllib.TOMLDecodeError as exc:
        raise JetxError(f"{path}: not valid TOML ({exc})") from None
    return parse_spec(data, source=str(path))
