"""Reading a run config: YAML file -> ``--set`` overrides -> validated :class:`SimConfig`.

:func:`config_from_dict` validates a plain mapping: the core sections field by field
(:func:`sphlab.spec.build`), the scenario's own section against its ``Params``, then the
checks that need both (the scenario's :meth:`~sphlab.scenarios.base.Scenario.check`,
obstacles inside the box, the spacing, the number of fluids). Every error is a
:class:`~sphlab.spec.ConfigError` naming the key path, the value and what was expected.

Hostile files are refused as config errors too: a file that is not UTF-8, YAML that does
not parse, and YAML aliases that expand to more than :data:`MAX_NODES` values (a "billion
laughs").
"""

from __future__ import annotations

import dataclasses
import difflib
import os
import stat
from collections.abc import Callable, Mapping
from typing import Any

import yaml

from sphlab.config import SimConfig
from sphlab.scenarios import get_scenario, scenario_names
from sphlab.spec import (ConfigError, build, did_you_mean, public_keys, to_plain,
                         yaml_colon_hint)

#: most values (scalars, list items, mapping entries) a config may expand to
MAX_NODES = 1_000_000
MAX_DEPTH = 64  # sections and lists nested deeper than this are refused
MAX_CONFIG_BYTES = 10_000_000  # a config file larger than this is refused unread


def config_from_dict(data: Mapping[str, Any] | None) -> SimConfig:
    """Validate a plain mapping (e.g. parsed YAML) into a SimConfig."""
    data = dict(data or {})
    _check_size(data, "<config>")
    name = data.get("scenario", "dam_break")
    if not isinstance(name, str) or name not in scenario_names():
        raise ConfigError("scenario", name, f"one of {sorted(scenario_names())}"
                          + did_you_mean(name, scenario_names()))
    scenario = get_scenario(name)
    section = data.pop(name, None)
    others = set(data) - {f.name for f in dataclasses.fields(SimConfig) if f.name != "params"}
    if others:
        key = sorted(map(str, others))[0]
        expected = (
            f"a section named after the scenario ({name!r})"
            if key in scenario_names()
            else f"one of {sorted(public_keys(SimConfig) | {name})}" + "".join(
                f" (did you mean {m!r}?)" for m in difflib.get_close_matches(
                    key, sorted(public_keys(SimConfig) | {name}), n=1))
        )
        raise ConfigError(key, data.get(key), expected)
    cfg = build(SimConfig, data, "")
    params = build(scenario.Params, section or {}, name)
    if not cfg.fluids:
        raise ConfigError("fluids", [], "at least one fluid")
    names = [f.name for f in cfg.fluids]
    for i, fl in enumerate(cfg.fluids):
        if not fl.name or "," in fl.name or names.index(fl.name) != i:
            raise ConfigError(f"fluids.{i}.name", fl.name,
                              "a unique, non-empty name without commas")
    cfg = dataclasses.replace(cfg, params=params)
    scenario.check(cfg)
    bx0, bx1, by0, by1 = scenario.box(cfg)
    for i, ob in enumerate(cfg.obstacles):
        x0, x1, y0, y1 = ob.bounds()
        if x0 < bx0 or x1 > bx1 or y0 < by0 or y1 > by1:
            raise ConfigError(f"obstacles.{i}", {k: v for k, v in to_plain(ob).items()
                                                  if v is not None},
                              f"an obstacle inside the domain [{bx0}, {bx1}] x "
                              f"[{by0}, {by1}] (its extent is [{x0:g}, {x1:g}] x "
                              f"[{y0:g}, {y1:g}])")
    side = min(bx1 - bx0, by1 - by0)
    sp = cfg.particles.spacing
    if sp is not None and not sp < side:
        raise ConfigError("particles.spacing", sp,
                          f"a spacing smaller than the domain's shorter side ({side:g} m)")
    used = scenario.fluids_used(cfg)
    if used < len(cfg.fluids):
        raise ConfigError("fluids", [f.name for f in cfg.fluids],
                          f"{used} fluid(s): scenario {name!r} with these settings "
                          f"uses only the first {used}")
    return cfg


def _nearby(path: str) -> str:
    """'; did you mean '<dir>/<name>'?' for the closest YAML file beside a missing one."""
    folder, name = os.path.split(os.fspath(path))
    try:
        names = [n for n in os.listdir(folder or ".") if n.endswith((".yaml", ".yml"))]
    except OSError:
        return ""
    close = difflib.get_close_matches(name, sorted(names), n=1, cutoff=0.6)
    return f"; did you mean {os.path.join(folder, close[0])!r}?" if close else ""


def strict_loader(twice: Callable[[Any, int, int], Exception]) -> type:
    """PyYAML's safe loader refusing a key given twice in one mapping (it keeps the last
    one silently: `t_end: 0.05` then `t_end: 0.1` ran to 0.1): raises ``twice(key, line,
    first line)``. Keys a merge (`<<: *base`) brings in may be given again: that is an
    override."""

    class Strict(yaml.SafeLoader):
        pass

    def mapping(loader, node, deep=False):
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue
            key = loader.construct_object(key_node, deep=deep)
            line = key_node.start_mark.line + 1
            try:
                first = seen.get(key)
            except TypeError:  # an unhashable key: construct_mapping names it
                break
            if first is not None:
                raise twice(key, line, first)
            seen[key] = line
        return loader.construct_mapping(node, deep=deep)

    Strict.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, mapping)
    return Strict


def read_yaml(path: str) -> dict[str, Any]:
    """The top-level mapping of a YAML config file (empty file: {})."""
    try:
        # non-blocking: a FIFO opens at once and is refused below instead of waiting
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
        with os.fdopen(fd, "rb") as fh:
            if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
                raise ConfigError(str(path), "<not a regular file>",
                                  "a config file (a regular file, not a device, pipe or "
                                  "directory)")
            raw = fh.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(str(path), "<unreadable file>",
                          f"a readable config file ({exc.strerror})"
                          + (_nearby(path) if isinstance(exc, FileNotFoundError) else "")
                          ) from None
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(str(path), f"<more than {MAX_CONFIG_BYTES:,} bytes>",
                          "a config file of ordinary size")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(str(path), f"<byte 0x{raw[exc.start]:02x} at offset {exc.start}>",
                          "a UTF-8 text file") from None
    try:
        loaded = yaml.load(text, Loader=strict_loader(lambda key, line, first: ConfigError(
            f"{path}, line {line}", key, f"each key once in a mapping (it is given on line "
            f"{first} too; YAML would keep the last one without a word)")))
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        hint = yaml_colon_hint(text, mark.line if mark is not None else None)
        raise ConfigError(str(path), "<unparsable YAML>",
                          f"valid YAML ({' '.join(str(exc).split())[:200]}){hint}") from None
    except ConfigError:  # a key given twice
        raise
    except RecursionError:
        raise ConfigError(str(path), "<YAML nested too deep to parse>",
                          f"a config nested at most {MAX_DEPTH} deep") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        raise ConfigError(str(path), "<a value Python cannot read>",
                          f"ordinary values ({' '.join(str(exc).split())[:200]})") from None
    if loaded is None:
        loaded = {}
    if not isinstance(loaded, dict):
        raise ConfigError(str(path), loaded, "a YAML mapping at the top level")
    _check_size(loaded, str(path))
    return loaded


def load_config(path: str | None = None, overrides: list[str] | tuple[str, ...] = ()) -> SimConfig:
    """Read a YAML file (or start from the defaults), apply ``key=value`` overrides, validate.

    Overrides use dotted keys for nested sections (``physics.kappa=300``), integer indices
    for list entries (``fluids.1.rho0=2000``); values are parsed as YAML
    (``time.dt=1e-4``, ``physics.gravity=[0, -9.81]``).
    """
    data = read_yaml(path) if path is not None else {}
    for item in overrides:
        apply_override(data, item)
    return config_from_dict(data)


def apply_override(data: dict[str, Any], item: str) -> None:
    """Apply one ``dotted.key=value`` override in place."""
    if "=" not in item:
        raise ConfigError("--set", item, "key=value (dotted keys for nested sections)")
    key, raw = item.split("=", 1)
    key = key.strip()
    if not key or any(not part for part in key.split(".")):
        raise ConfigError("--set", item, "a non-empty dotted key before '='")
    try:
        value = yaml.safe_load(raw) if raw.strip() else None
    except yaml.YAMLError:
        value = raw
    except (RecursionError, ValueError) as exc:
        raise ConfigError(key, "<a value Python cannot read>",
                          f"an ordinary value ({' '.join(str(exc).split())[:200]})") from None
    _check_size(value, key)
    node: Any = data
    parts = key.split(".")
    for depth, part in enumerate(parts):
        where = ".".join(parts[: depth + 1])
        last = depth == len(parts) - 1
        if isinstance(node, list):  # list entries by index: fluids.1.rho0
            if not (part.isascii() and part.isdigit()) or int(part) >= len(node):
                parent = ".".join(parts[:depth])
                more = (f"; the list has {len(node)} entr{'y' if len(node) == 1 else 'ies'}: "
                        f"to add one, give the whole list (--set '{parent}=[..., ...]')"
                        if part.isascii() and part.isdigit() else "")
                raise ConfigError(where, part,
                                  f"an index (0 to {len(node) - 1}) of the list{more}")
            if last:
                node[int(part)] = value
                return
            node = node[int(part)]
            continue
        if not isinstance(node, dict):
            raise ConfigError(".".join(parts[:depth]), node, "a section (mapping)")
        if last:
            node[part] = value
            return
        child = node.get(part)
        if child is None:
            nxt = parts[depth + 1]
            if part == "fluids":
                child = [{"name": "water", "rho0": 1000.0}]
            elif nxt.isascii() and nxt.isdigit():  # an entry of a list the file leaves out
                child = _default_list(data, parts[: depth + 1])
            else:
                child = {}
            node[part] = child
        node = child


def _default_list(data: Mapping[str, Any], parts: list[str]) -> list | dict:
    """A copy of the default value at the dotted key ``parts`` when it is a list (so
    that ``forcing.shake_amplitude.0=3`` sets one entry of the default list), else an
    empty section."""
    scenario = data.get("scenario")
    try:
        node: Any = config_from_dict({"scenario": scenario} if scenario else {}).to_dict()
    except ConfigError:
        return {}
    for part in parts:
        if not isinstance(node, dict) or part not in node:
            return {}
        node = node[part]
    return list(node) if isinstance(node, list) else {}


def _check_size(value: Any, where: str, limit: int = MAX_NODES) -> None:
    """Refuse a value that expands (YAML aliases included) to more than ``limit`` nodes,
    or that nests deeper than MAX_DEPTH.

    The walk stops as soon as the count passes the limit, so it is cheap however large
    the expansion would be."""
    count = 0
    stack = [(value, 0)]
    while stack:
        node, depth = stack.pop()
        count += 1
        if count > limit:
            raise ConfigError(where, "<a value expanding to more than "
                              f"{limit:,} entries>", "a config of ordinary size (YAML "
                              "aliases that expand this far are refused)")
        if depth > MAX_DEPTH:
            raise ConfigError(where, f"<a value nested more than {MAX_DEPTH} deep>",
                              "a config of ordinary depth")
        if isinstance(node, dict):
            stack.extend((k, depth + 1) for k in node.keys())
            stack.extend((v, depth + 1) for v in node.values())
        elif isinstance(node, list | tuple):
            stack.extend((v, depth + 1) for v in node)
