"""Scenario files: the hardened YAML loader, ``base:`` inheritance, ``KEY=VALUE`` overrides, `load_scenario`.

The loader refuses what a scenario never needs and a hostile or damaged file may hold: more than
`MAX_YAML_BYTES`, text that is not UTF-8, duplicate keys, alias bombs, integers of hundreds of digits; each
refusal is a `ScenarioError` naming the key and the file. The schema the mapping is checked against is
`absorber_ros.params`'s.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any

import yaml

from .errors import ScenarioError
from .params import Scenario, from_dict


def scenario_dir() -> Path:
    """The shipped ``scenarios/``: the source tree's, or ``share/absorber_ros/scenarios`` once installed."""
    for cand in (
        Path(__file__).resolve().parent.parent / "scenarios",
        Path(sys.prefix) / "share" / "absorber_ros" / "scenarios",
    ):
        if (cand / "default.yaml").is_file():
            return cand
    return Path(sys.prefix) / "share" / "absorber_ros" / "scenarios"


class _Loader(yaml.SafeLoader):
    """SafeLoader that also reads `2.0e6` and `1e-4` as floats (YAML 1.2), not strings."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)?(?:\.[0-9_]*)?(?:[eE][-+]?[0-9]+)$|^[-+]?[0-9][0-9_]*\.[0-9_]*$"
               r"|^[-+]?\.(?:inf|Inf|INF)$|^\.(?:nan|NaN|NAN)$"),
    list("-+0123456789."),
)


MAX_YAML_BYTES = 1 << 20
"""A scenario file larger than this (1 MiB) is refused unread."""
MAX_YAML_NODES = 100_000
"""Nodes of a YAML document with every alias expanded; more is an alias bomb, refused before building."""
MAX_INT_DIGITS = 100
"""An integer with more digits than this is refused where it is read (no scenario value has more than 20; Python
refuses to convert ones over 4300 at all)."""


def _key_text(node: yaml.Node) -> str:
    return str(node.value) if isinstance(node, yaml.ScalarNode) else f"<{node.tag.rsplit(':', 1)[-1]}>"


def _check_nodes(root: yaml.Node, where: str) -> None:
    """Refuse duplicate keys and documents whose alias expansion exceeds `MAX_YAML_NODES` (or recurses)."""
    sizes: dict[int, int] = {}
    seen_dup: set[int] = set()
    stack: list[tuple[yaml.Node, str, bool]] = [(root, "", False)]
    active: set[int] = set()
    while stack:
        node, path, done = stack.pop()
        nid = id(node)
        children: list[tuple[yaml.Node, str]] = []
        if isinstance(node, yaml.ScalarNode) and node.tag == "tag:yaml.org,2002:int":
            digits = sum(ch.isdigit() for ch in str(node.value))
            if digits > MAX_INT_DIGITS:
                raise ScenarioError(path or "value", f"an integer of {digits} digits is out of range for every "
                                    "scenario value (they have at most 20)")
        if isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                children.append((k, path))
                children.append((v, f"{path}.{_key_text(k)}" if path else _key_text(k)))
        elif isinstance(node, yaml.SequenceNode):
            children = [(v, f"{path}[{i}]") for i, v in enumerate(node.value)]
        if done:
            active.discard(nid)
            sizes[nid] = 1 + sum(sizes[id(c)] for c, _ in children)
            if sizes[nid] > MAX_YAML_NODES:
                raise ScenarioError(path or "scenario", f"{where}: more than {MAX_YAML_NODES} values once its "
                                    "aliases (*name) are expanded (an alias bomb?); scenarios need far fewer")
            continue
        if nid in sizes:
            continue
        if nid in active:
            raise ScenarioError(path or "scenario", f"{where}: an alias refers to a node containing itself")
        if isinstance(node, yaml.MappingNode) and nid not in seen_dup:
            seen_dup.add(nid)
            first: dict[str, yaml.Node] = {}
            for k, _ in node.value:
                if k.tag == "tag:yaml.org,2002:merge":
                    continue
                name = _key_text(k)
                if name in first:
                    key = f"{path}.{name}" if path else name
                    raise ScenarioError(key, f"{where}: duplicate key (line {first[name].start_mark.line + 1} "
                                        f"and line {k.start_mark.line + 1}); give each key once")
                first[name] = k
        active.add(nid)
        stack.append((node, path, True))
        stack.extend((c, p, False) for c, p in children if id(c) not in sizes)


def yaml_load(text: str, where: str = "YAML text") -> Any:
    """Parse YAML text with the scenario loader; duplicate keys and alias bombs raise `ScenarioError`."""
    loader = _Loader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _check_nodes(node, where)
        return loader.construct_document(node)
    finally:
        loader.dispose()


def parse_value(text: str) -> Any:
    """Parse the VALUE of a ``KEY=VALUE`` override as YAML (numbers, null, true, lists)."""
    try:
        return yaml_load(text)
    except yaml.YAMLError:
        return text


def apply_overrides(data: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """Set dotted keys (``impact.mass``) in a nested dict copy; unknown sections are caught later."""
    out = _deep_copy(data)
    for dotted, value in overrides.items():
        parts = dotted.split(".")
        cur = out
        for i, part in enumerate(parts[:-1]):
            nxt = cur.get(part)
            if nxt is None:
                nxt = {}
                cur[part] = nxt
            if not isinstance(nxt, dict):
                raise ScenarioError(".".join(parts[: i + 1]), "is a value, not a section")
            cur = nxt
        cur[parts[-1]] = value
    return out


def _deep_copy(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _deep_copy(v) for k, v in d.items()}
    if isinstance(d, list):
        return [_deep_copy(v) for v in d]
    return d


def resolve_scenario_path(name_or_path: str, relative_to: Path | None = None, key: str = "scenario",
                          where: str = "") -> Path:
    """A scenario name (``default``) or a path to a YAML file (relative to `relative_to`, else the cwd).

    `where` (the including file) prefixes the error messages.
    """
    if not name_or_path.strip():
        raise ScenarioError(key, f"{where}is empty; give a scenario name or a YAML file")
    p = Path(name_or_path).expanduser()
    if relative_to is not None and not p.is_absolute():
        p = relative_to / p
    looks_like_path = p.suffix in (".yaml", ".yml") or "/" in name_or_path
    if looks_like_path or p.is_file() or (relative_to is None and p.exists()):
        if p.is_dir():
            raise ScenarioError(key, f"{where}{str(p)!r} is a folder, not a scenario file")
        if p.exists() and not p.is_file():  # a FIFO, a device: say what it is (`paths.check_input_file`)
            from .paths import InputPathError, check_input_file

            try:
                check_input_file(p, "scenario")
            except InputPathError as exc:
                raise ScenarioError(key, f"{where}{exc}") from None
        if not p.is_file():
            raise ScenarioError(key, f"{where}file {str(p)!r} does not exist")
        return p
    cand = scenario_dir() / f"{name_or_path}.yaml"
    if not cand.is_file():
        known = ", ".join(sorted(x.stem for x in scenario_dir().glob("*.yaml")))
        raise ScenarioError(key, f"{where}{name_or_path!r} is neither a file nor a known scenario ({known})")
    return cand


def read_yaml_mapping(path: Path, key: str, kind: str = "scenario file") -> dict[str, Any]:
    """The mapping in one YAML file (a scenario's, no inheritance; a campaign spec's): size, encoding and YAML
    checked, each refusal naming the file."""
    from .paths import InputPathError, check_input_file

    try:
        check_input_file(path, kind)  # a FIFO or a device would block or never end
    except InputPathError as exc:
        raise ScenarioError(key, str(exc)) from None
    try:
        size = path.stat().st_size
        if size > MAX_YAML_BYTES:
            raise ScenarioError(key, f"{path} is {size} bytes; a {kind} is at most {MAX_YAML_BYTES}")
        raw = path.read_bytes()
    except OSError as exc:
        raise ScenarioError(key, f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise ScenarioError(key, f"{path} is not UTF-8 text (byte {exc.start}, line {line}: "
                            f"{raw[exc.start:exc.start + 1]!r}); save it as UTF-8") from None
    try:
        data = yaml_load(text, str(path))
    except yaml.YAMLError as exc:
        raise ScenarioError(key, f"{path} is not valid YAML: {exc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ScenarioError(key, f"{path} must hold a mapping at the top level, not a {type(data).__name__}")
    return data


def load_scenario_dict(name_or_path: str) -> dict[str, Any]:
    """The raw mapping of a scenario file, with ``base:`` inheritance resolved.

    A ``base:`` path is relative to the file that names it; a bare name is a shipped scenario.
    """
    return _load_with_bases(resolve_scenario_path(name_or_path), (), "scenario")


def _load_with_bases(path: Path, chain: tuple[Path, ...], key: str) -> dict[str, Any]:
    real = path.resolve()
    if real in chain:
        cycle = " -> ".join(str(p) for p in (*chain[chain.index(real):], real))
        raise ScenarioError("base", f"in {chain[-1]}: `base` makes a cycle: {cycle}")
    data = read_yaml_mapping(path, key)
    if "base" not in data:
        return data
    base = data.pop("base")
    if not isinstance(base, str) or not base.strip():
        what = "is empty" if base is None or base == "" else f"is {base!r}"
        raise ScenarioError("base", f"in {path}: {what}; give a scenario name (default) or a YAML file "
                            "relative to this one, or remove the key")
    parent = resolve_scenario_path(base, path.parent, "base", f"in {path}: ")
    return _merge(_load_with_bases(parent, (*chain, real), "base"), data)


def _merge(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    out = _deep_copy(a)
    for k, v in b.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = _deep_copy(v)
    return out


def load_scenario(name_or_path: str = "default", overrides: dict[str, Any] | None = None) -> Scenario:
    """Load, override and validate a scenario; raises `ScenarioError` naming the bad key."""
    data = load_scenario_dict(name_or_path)
    if overrides:
        data = apply_overrides(data, overrides)
    return from_dict(Scenario, data)


def parse_overrides(pairs: list[str]) -> dict[str, Any]:
    """``["impact.mass=4", ...]`` -> ``{"impact.mass": 4}``."""
    out: dict[str, Any] = {}
    for pair in pairs:
        if "=" not in pair:
            raise ScenarioError(pair, "overrides are KEY=VALUE, e.g. impact.mass=4.0")
        k, v = pair.split("=", 1)
        try:
            out[k.strip()] = parse_value(v)
        except ScenarioError as exc:  # raised on the bare value: name the key it was for
            raise ScenarioError(k.strip(), exc.message) from None
    return out
