"""Campaign specs: YAML over a base scenario, validated up front, expanded to runs with a stable hash.

A spec names a ``base`` scenario with ``set`` overrides, ``axes`` over any scenario key (lists,
``{linspace: [lo, hi, n]}``, ``{logspace: [lo, hi, n]}``, the latter with the exponents' ends as
values, not exponents), ``zip`` groups of axes that move together, ``strategies`` (registered names,
``passive_tuned``, or ``all``: every one but the ``reference`` controllers) and ``seeds`` (a count
N = seeds 0..N-1, or a list). The runs are the cartesian product of the axes (zip groups count as
one axis), then the strategies, then the seeds, in that order, so the runs of one scenario sit next
to each other.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import re
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import AbsorberError, ScenarioError
from ..params import SCENARIO_KEYS, Scenario, from_dict
from ..physics.model import load_force_law
from ..physics.plant import draws_from_seed
from ..scenario_file import apply_overrides, load_scenario_dict, parse_overrides, read_yaml_mapping

PASSIVE_TUNED = "passive_tuned"
"""Not a controller: `passive` at `absorber_ros.tuning`'s best constant area for the run's scenario."""
MAX_RUNS = 1_000_000
"""Campaigns above this many runs need ``--yes``."""
MAX_AXIS_VALUES = 1_000_000
"""The most values one axis (or `seeds:` count) may hold, `--yes` or not: each is held and checked up front and
listed in ``DIR/campaign.yaml`` (``{linspace: [3, 6, 1000000000]}`` took 24 GB and 85 s, and ended without a
refusal)."""
SPEC_KEYS = ("name", "description", "base", "set", "axes", "zip", "strategies", "seeds", "scheduler", "batch",
             "timeout")


class CampaignError(AbsorberError, ValueError):
    """A campaign spec, its results directory or its options are invalid; names the key and what is allowed."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        super().__init__(f"`{key}`: {message}" if key else message)


class CampaignWarning(UserWarning):
    """A campaign that runs, but maybe not as its user meant (`CampaignSpec.notes`)."""


def strategy_names() -> tuple[str, ...]:
    """Every name a spec may list: the controller registry, then `passive_tuned`."""
    from ..control import controller_names

    return (*controller_names(), PASSIVE_TUNED)


def all_strategies() -> tuple[str, ...]:
    """What ``strategies: all`` runs: every registered controller but the `reference` ones (NMPC, ~100x an
    IPC run, is listed by name when wanted), then `passive_tuned`."""
    from ..control import controller_names

    reference = set(controller_names("reference"))
    return (*(n for n in controller_names() if n not in reference), PASSIVE_TUNED)


@dataclass(frozen=True)
class Run:
    """One run of a campaign: its index, the axis values, the strategy and the seed."""

    index: int
    values: tuple[tuple[str, Any], ...]
    strategy: str
    seed: int | None
    """None: the scenario's own `control.seed`."""

    def overrides(self) -> dict[str, Any]:
        out = dict(self.values)
        if self.seed is not None:
            out["control.seed"] = self.seed
        return out


@dataclass(frozen=True)
class CampaignSpec:
    """A validated campaign: everything needed to expand and run it (`scheduler`/`batch`/`timeout` do not change
    the results of the runs that finish)."""

    name: str
    base: str
    set: dict[str, Any]
    axes: dict[str, tuple[Any, ...]]
    zip: tuple[tuple[str, ...], ...]
    strategies: tuple[str, ...]
    seeds: tuple[int, ...] | None
    description: str = ""
    scheduler: str | None = None
    batch: int | None = None
    """Runs per task; default: the runs of one scenario point (strategies x seeds), at most 32."""
    timeout: float | None = None
    """Wall seconds a run may take before it is stopped and becomes an error row (`worker.deadline`)."""
    base_data: dict[str, Any] = field(default_factory=dict, repr=False, compare=False)
    """The base scenario's mapping with `set` applied (what every run overrides)."""
    notes: tuple[str, ...] = field(default=(), compare=False)
    """What the user should know before running it that is not an error (`run_campaign` warns them)."""

    @property
    def dimensions(self) -> tuple[tuple[str, ...], ...]:
        """The product's factors: each zip group once (at its first key's place), every other axis alone."""
        out: list[tuple[str, ...]] = []
        seen: set[str] = set()
        for key in self.axes:
            if key in seen:
                continue
            group = next((g for g in self.zip if key in g), (key,))
            out.append(group)
            seen.update(group)
        return tuple(out)

    @property
    def n_points(self) -> int:
        return math.prod(len(self.axes[g[0]]) for g in self.dimensions)

    @property
    def runs_per_point(self) -> int:
        """One scenario point's runs: its strategies x seeds."""
        return len(self.strategies) * (len(self.seeds) if self.seeds is not None else 1)

    @property
    def n_runs(self) -> int:
        return self.n_points * self.runs_per_point

    def batch_size(self, minimum: int = 1, workers: int = 1) -> int:
        """Runs per task: the spec's `batch:`, else one scenario point's runs (at most 32), or as many whole
        points' as make `minimum` (the executor's own floor; a point's runs share its oracle), and no more
        than leaves 4 tasks to each of `workers` (a small campaign keeps every worker busy)."""
        if self.batch is not None:
            return self.batch
        point = min(32, self.runs_per_point)
        size = point * max(1, math.ceil(minimum / point))
        return max(1, min(size, math.ceil(self.n_runs / (4 * max(1, workers)))))

    def runs(self) -> Iterator[Run]:
        """All runs, lazily, in campaign order."""
        factors = [list(zip(*(self.axes[k] for k in g), strict=True)) for g in self.dimensions]
        dims = self.dimensions
        seeds: tuple[int | None, ...] = self.seeds if self.seeds is not None else (None,)
        i = 0
        for point in itertools.product(*factors):
            values = tuple((k, v) for g, vals in zip(dims, point, strict=True) for k, v in zip(g, vals, strict=True))
            for strategy in self.strategies:
                for seed in seeds:
                    yield Run(i, values, strategy, seed)
                    i += 1

    def resolved(self) -> dict[str, Any]:
        """The spec as stored in ``DIR/campaign.yaml`` (values expanded to lists)."""
        return {
            "name": self.name, "description": self.description, "base": self.base, "set": dict(self.set),
            "axes": {k: list(v) for k, v in self.axes.items()}, "zip": [list(g) for g in self.zip],
            "strategies": list(self.strategies), "seeds": list(self.seeds) if self.seeds is not None else None,
        }

    def fingerprint(self) -> str:
        """Identity of the campaign's results (base scenario content included; executor options excluded)."""
        return stable_hash({"spec": self.resolved(), "base": self.base_data})


def stable_hash(obj: Any) -> str:
    """sha256 of the canonical JSON of `obj` (sorted keys, repr floats), first 16 hex digits."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_json_default)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _json_default(obj: Any) -> Any:
    if isinstance(obj, tuple):
        return list(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"not JSON serialisable: {obj!r}")


def run_hash(scenario: Scenario, strategy: str) -> str:
    """Resume key of a run: its fully resolved scenario (seed included) and its strategy."""
    return stable_hash({"scenario": scenario.to_dict(), "strategy": strategy})


def flatten(data: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"impact": {"mass": 3}}`` -> ``{"impact.mass": 3}`` (dotted keys pass through)."""
    out: dict[str, Any] = {}
    for k, v in data.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, dict) and v:
            out.update(flatten(v, key))
        else:
            out[key] = v
    return out


def _number(x: Any, key: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
        raise CampaignError(key, f"expected a finite number, got {x!r}")
    return float(x)


def axis_values(raw: Any, key: str) -> tuple[Any, ...]:
    """A list of values, or ``{linspace: [lo, hi, n]}`` / ``{logspace: [lo, hi, n]}`` (lo, hi > 0)."""
    if isinstance(raw, list):
        if not raw:
            raise CampaignError(key, "an axis needs at least one value")
        if len(raw) > MAX_AXIS_VALUES:
            raise CampaignError(key, f"an axis holds at most {MAX_AXIS_VALUES} values, got {len(raw)}")
        return tuple(raw)
    if isinstance(raw, dict) and len(raw) == 1:
        ((kind, args),) = raw.items()
        if kind in ("linspace", "logspace"):
            k = f"{key}.{kind}"
            if not isinstance(args, list) or len(args) != 3:
                raise CampaignError(k, f"expected [lo, hi, n], got {args!r}")
            lo, hi = _number(args[0], f"{k}[0]"), _number(args[1], f"{k}[1]")
            n = args[2]
            if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_AXIS_VALUES:
                raise CampaignError(f"{k}[2]", f"the number of values must be an integer in [1, {MAX_AXIS_VALUES}], "
                                               f"got {n!r}")
            if kind == "logspace":
                if lo <= 0.0 or hi <= 0.0:
                    raise CampaignError(k, "logspace needs lo > 0 and hi > 0 (the values, not exponents), "
                                        f"got {args!r}")
                vals = np.geomspace(lo, hi, n)
            else:
                vals = np.linspace(lo, hi, n)
            return tuple(float(v) for v in vals)
    raise CampaignError(key, f"expected a list of values, {{linspace: [lo, hi, n]}} or {{logspace: [lo, hi, n]}}, "
                             f"got {raw!r}")


def scenario_for(base_data: dict[str, Any], overrides: dict[str, Any]) -> Scenario:
    """The scenario of one run: the base mapping (with `set`) plus the run's overrides, validated."""
    return from_dict(Scenario, apply_overrides(base_data, overrides))


MAX_TIMEOUT_S = 86_400.0


def check_timeout(value: Any, key: str) -> float | None:
    """A run's wall-time limit in seconds: None (no limit) or a number in (0, `MAX_TIMEOUT_S`]."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 < value <= MAX_TIMEOUT_S:
        raise CampaignError(key, f"a run's wall-time limit in seconds must be a number in (0, {MAX_TIMEOUT_S:g}], "
                                 f"got {value!r}")
    return float(value)


SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
"""The Dask transports an address may name (`distributed.comm`); none given means tcp."""
_ADDRESS = re.compile(r"^(?:(?P<scheme>[a-z]+)://)?(?P<host>\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):(?P<port>[0-9]{1,5})/?$")


def check_scheduler(value: Any, key: str) -> str:
    """A Dask scheduler's address, ``[SCHEME://]HOST:PORT`` (SCHEME one of `SCHEMES`, PORT in [1, 65535])."""
    m = _ADDRESS.match(value) if isinstance(value, str) else None
    if m is None or (m["scheme"] or "tcp") not in SCHEMES or not 1 <= int(m["port"]) <= 65535:
        raise CampaignError(key, f"expected a Dask scheduler's address [SCHEME://]HOST:PORT (SCHEME one of "
                                 f"{', '.join(SCHEMES)}; PORT in [1, 65535]), e.g. tcp://10.0.0.5:8786, got {value!r}")
    return value


def check_size(n_runs: int, yes: bool) -> None:
    """Refuse a campaign of more than `MAX_RUNS` runs unless `yes`."""
    if n_runs > MAX_RUNS and not yes:
        raise CampaignError("campaign", f"{n_runs} runs is more than {MAX_RUNS}; pass --yes (yes=True) to run it "
                                        "anyway")


def parse_spec(data: Any, origin: str = "campaign", cli_set: dict[str, Any] | None = None,
               yes: bool = False) -> CampaignSpec:
    """Validate a spec mapping; every axis key and value is checked by building its scenario, once the size
    is known to be allowed (`check_size`: a million values would take minutes to check)."""
    if not isinstance(data, dict):
        raise CampaignError("", f"{origin} must hold a mapping at the top level")
    for k in data:
        if k not in SPEC_KEYS:
            hint = ""
            if k in SCENARIO_KEYS:
                hint = (f"; {origin} looks like a scenario file: a campaign names its scenario in `base:` (and sweeps "
                        "it over `axes:`), or run it alone with `absorber sim --scenario FILE`")
            raise CampaignError(str(k), f"unknown key; allowed keys here: {', '.join(SPEC_KEYS)}{hint}")
    base = data.get("base", "default")
    if not isinstance(base, str) or not base:
        raise CampaignError("base", f"expected a scenario name or file, got {base!r}")
    sets = data.get("set") or {}
    if not isinstance(sets, dict):
        raise CampaignError("set", f"expected a mapping of scenario keys to values, got {sets!r}")
    sets = {**flatten(sets), **(cli_set or {})}
    base_data = apply_overrides(load_scenario_dict(base), sets)
    load_force_law(scenario_for(base_data, {}).disturbance.custom)  # a law that cannot load: every run would fail

    raw_axes = data.get("axes") or {}
    if not isinstance(raw_axes, dict):
        raise CampaignError("axes", f"expected a mapping of scenario keys to values, got {raw_axes!r}")
    axes: dict[str, tuple[Any, ...]] = {}
    for key, raw in raw_axes.items():
        if not isinstance(key, str):
            raise CampaignError("axes", f"axis keys are dotted scenario keys like impact.mass, got {key!r}")
        vals = axis_values(raw, f"axes.{key}")
        if key in sets:
            raise CampaignError(f"axes.{key}", "is also fixed in `set`; remove it from one of them")
        for other, where in [*((k, "`set`") for k in sets), *((k, "an axis") for k in axes)]:
            if _nested(key, other):
                raise CampaignError(f"axes.{key}", f"overlaps {other!r} in {where} (one holds the other's value, and "
                                                   "which one a run gets is not clear); keep one of them")
        if _nested(key, "control.seed") and "seeds" in data:
            raise CampaignError(f"axes.{key}", "use `seeds:` or a control.seed axis, not both")
        axes[key] = vals

    raw_zip = data.get("zip") or []
    if not isinstance(raw_zip, list) or not all(isinstance(g, list) for g in raw_zip):
        raise CampaignError("zip", f"expected a list of lists of axis keys, got {raw_zip!r}")
    groups: list[tuple[str, ...]] = []
    used: set[str] = set()
    for i, g in enumerate(raw_zip):
        if len(g) < 2:
            raise CampaignError(f"zip[{i}]", f"a zip group needs two or more axes, got {g!r}")
        for k in g:
            if k not in axes:
                raise CampaignError(f"zip[{i}]", f"{k!r} is not an axis; axes: {', '.join(axes) or '(none)'}")
            if k in used:
                raise CampaignError(f"zip[{i}]", f"{k!r} is in more than one zip group")
            used.add(k)
        lens = {k: len(axes[k]) for k in g}
        if len(set(lens.values())) != 1:
            raise CampaignError(f"zip[{i}]", "axes that move together need the same number of values, got "
                                + ", ".join(f"{k}: {n}" for k, n in lens.items()))
        groups.append(tuple(g))

    known = strategy_names()
    raw_str = data.get("strategies", ["assumed_kinematics"])
    if raw_str == "all":
        strategies = all_strategies()
    else:
        if isinstance(raw_str, str):
            raw_str = [raw_str]
        if not isinstance(raw_str, list) or not raw_str:
            raise CampaignError("strategies", f"expected a list of strategy names or `all`, got {raw_str!r}")
        for i, n in enumerate(raw_str):
            if n not in known:
                raise CampaignError(f"strategies[{i}]", f"{n!r} is not one of {', '.join(known)}")
        if len(set(raw_str)) != len(raw_str):
            raise CampaignError("strategies", f"lists a strategy twice: {raw_str!r}")
        strategies = tuple(raw_str)

    seeds: tuple[int, ...] | None = None
    raw_seeds = data.get("seeds")
    if raw_seeds is not None:
        if isinstance(raw_seeds, bool):
            raise CampaignError("seeds", f"expected a count or a list of seeds, got {raw_seeds!r}")
        if isinstance(raw_seeds, int):
            if not 1 <= raw_seeds <= MAX_AXIS_VALUES:
                raise CampaignError("seeds", f"a count of seeds must be in [1, {MAX_AXIS_VALUES}], got {raw_seeds}")
            seeds = tuple(range(raw_seeds))
        elif isinstance(raw_seeds, list) and raw_seeds:
            if len(raw_seeds) > MAX_AXIS_VALUES:
                raise CampaignError("seeds", f"a list of at most {MAX_AXIS_VALUES} seeds, got {len(raw_seeds)}")
            for i, s in enumerate(raw_seeds):
                if isinstance(s, bool) or not isinstance(s, int):
                    raise CampaignError(f"seeds[{i}]", f"expected an integer seed, got {s!r}")
            if len(set(raw_seeds)) != len(raw_seeds):
                raise CampaignError("seeds", "lists a seed twice")
            seeds = tuple(raw_seeds)
        else:
            raise CampaignError("seeds", f"expected a count or a non-empty list of seeds, got {raw_seeds!r}")

    scheduler = data.get("scheduler")
    if scheduler is not None:
        check_scheduler(scheduler, "scheduler")
    batch = data.get("batch")
    if batch is not None and (isinstance(batch, bool) or not isinstance(batch, int) or not 1 <= batch <= 10_000):
        raise CampaignError("batch", f"runs per task must be an integer in [1, 10000], got {batch!r}")
    timeout = check_timeout(data.get("timeout"), "timeout")
    name = data.get("name", Path(origin).stem)
    desc = data.get("description", "")
    if not isinstance(name, str) or not isinstance(desc, str):
        raise CampaignError("name", "`name` and `description` are strings")
    spec = CampaignSpec(name, base, sets, axes, tuple(groups), tuple(strategies), seeds, desc, scheduler, batch,
                        timeout, base_data)
    check_size(spec.n_runs, yes)
    for i, seed in enumerate(raw_seeds if isinstance(raw_seeds, list) else ()):
        try:
            scenario_for(base_data, {"control.seed": seed})
        except ScenarioError as exc:
            raise CampaignError(f"seeds[{i}]", str(exc)) from exc
    seeded = draws_from_seed(scenario_for(base_data, {}))
    for g in spec.dimensions:  # an axis alone, a zip group's values together
        seen: dict[Any, int] = {}  # a digest per value, not the scenarios (an axis may hold a million values)
        law = "disturbance.custom" in g
        for j in range(len(axes[g[0]])):
            s = scenario_for(base_data, {k: axes[k][j] for k in g})
            seeded = seeded or draws_from_seed(s)
            if law:
                load_force_law(s.disturbance.custom)
            first = seen.setdefault(_digest(s), j)
            if first != j and scenario_for(base_data, {k: axes[k][first] for k in g}) == s:
                where = f"axes.{g[0]}" if len(g) == 1 else f"zip[{groups.index(g)}]"
                raise CampaignError(where, f"values #{first} ({_values(axes, g, first)}) and #{j} "
                                           f"({_values(axes, g, j)}) give the same scenario, so every run of "
                                           "theirs would be made twice; remove one")
    n_seeds = len(seeds) if seeds is not None else len(axes.get("control.seed", ()))
    if n_seeds > 1 and not seeded:
        where = "seeds" if seeds is not None else "axes.control.seed"
        spec = replace(spec, notes=(f"`{where}`: no run of this campaign draws from its seed (no sensor has noise or "
                                    f"dropout), so each point's {n_seeds} seeds give the same run {n_seeds} times; "
                                    "for a Monte Carlo over sensor noise, use a noisy base (e.g. `base: noisy`)",))
    return spec


def _digest(s: Scenario) -> Any:
    try:
        return hash(s)
    except TypeError:
        return stable_hash(s.to_dict())


def _values(axes: dict[str, tuple[Any, ...]], group: tuple[str, ...], j: int) -> str:
    return ", ".join(f"{k}={axes[k][j]!r}" for k in group)


def _nested(a: str, b: str) -> bool:
    """Whether dotted keys `a` and `b` name the same value or one holds the other (``impact``, ``impact.mass``)."""
    return a == b or a.startswith(b + ".") or b.startswith(a + ".")


def load_campaign(path: str | Path, overrides: dict[str, Any] | list[str] | None = None,
                  yes: bool = False) -> CampaignSpec:
    """Load and validate a campaign YAML; `overrides` (``--set``) are added to its `set:`; `yes`: allow more than
    `MAX_RUNS` runs (`check_size`)."""
    p = Path(path)
    if p.is_dir():
        raise CampaignError("campaign", f"{str(p)!r} is a folder, not a campaign spec")
    if not p.is_file():
        raise CampaignError("campaign", f"file {str(p)!r} does not exist")
    try:
        data: Any = read_yaml_mapping(p, "campaign", "campaign spec")
    except ScenarioError as exc:
        raise CampaignError("campaign", exc.message) from None
    if not data:
        raise CampaignError("campaign", f"{p} is empty; a campaign spec names at least its `axes:` or `strategies:` "
                                        "(see campaigns/)")
    if isinstance(overrides, list):
        overrides = parse_overrides(overrides)
    base = data.get("base") if isinstance(data, dict) else None
    if isinstance(base, str) and base.endswith((".yaml", ".yml")) and not Path(base).is_file() \
            and (p.parent / base).is_file():
        data = {**data, "base": str(p.parent / base)}
    return parse_spec(data, str(p), overrides, yes)
