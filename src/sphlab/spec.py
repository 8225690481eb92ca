"""Config machinery shared by the core sections and the scenarios' own sections.

A config section is a frozen keyword-only dataclass whose fields are made with
:func:`spec` (a default, a help text and validation rules). :func:`build` validates a
plain mapping (parsed YAML) against such a class, field by field, and raises
:class:`ConfigError` naming the key path, the value and what was expected. Values in
messages are shown truncated (:func:`show`), so a huge or deeply nested value never
makes a huge message.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import field
from typing import Any

#: longest rendering of a value in an error message (characters)
MAX_SHOWN = 120


def show(value: Any, limit: int = MAX_SHOWN) -> str:
    """repr(value), cut to ``limit`` characters (containers are walked only that far)."""
    text = _bounded_repr(value, limit + 1)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _bounded_repr(value: Any, budget: int) -> str:
    if isinstance(value, list | tuple):
        open_, close = ("[", "]") if isinstance(value, list) else ("(", ")")
        parts, used = [], 1
        for item in value:
            if used > budget:
                parts.append("...")
                break
            r = _bounded_repr(item, budget - used)
            parts.append(r)
            used += len(r) + 2
        return open_ + ", ".join(parts) + close
    if isinstance(value, dict):
        parts, used = [], 1
        for key, item in value.items():
            if used > budget:
                parts.append("...")
                break
            r = f"{_bounded_repr(key, budget - used)}: {_bounded_repr(item, budget - used)}"
            parts.append(r)
            used += len(r) + 2
        return "{" + ", ".join(parts) + "}"
    if isinstance(value, str) and len(value) > budget:
        return repr(value[:budget]) + "..."
    return repr(value)


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range.

    The message always has the form ``<key.path>: got <value>; expected <what>``.
    """

    def __init__(self, path: str, value: Any, expected: str):
        self.path = path
        self.value = value
        self.expected = expected
        super().__init__(f"{path}: got {show(value)}; expected {expected}")


def spec(default: Any = dataclasses.MISSING, *, help: str, **rules: Any) -> Any:
    """A dataclass field with a help text and validation rules (gt, ge, lt, le, choices)."""
    meta = {"help": help, **rules}
    if isinstance(default, list | dict | tuple) or dataclasses.is_dataclass(default):
        value = default
        return field(default_factory=lambda: value, metadata=meta)
    return field(default=default, metadata=meta)


def public_keys(cls: type) -> set[str]:
    return {f.name for f in dataclasses.fields(cls) if not f.metadata.get("internal")}


def _join(path: str, key: str | int) -> str:
    """The dotted key of ``key`` in ``path``, as ``--set`` takes it (fluids.1.rho0)."""
    return f"{path}.{key}" if path else str(key)


def _colon_fix(text: str, known) -> str | None:
    """'xmin: 0.0' for a text 'xmin:0.0' (a colon with no space after it) whose part
    before the colon is, or is close to, one of the ``known`` keys; else None."""
    head, sep, tail = text.partition(":")
    head, tail = head.strip(), tail.strip()
    if not sep or not head or not tail or tail.startswith(("/", ":")):
        return None
    head = head if head in known else _closest(head, known)
    return None if head is None else f"{head}: {tail}"


def _closest(text: Any, choices) -> str | None:
    """The choice closest to ``text`` (difflib), None if none is close."""
    close = difflib.get_close_matches(str(text), sorted(map(str, choices)), n=1)
    return close[0] if close else None


def unknown_key_hint(key: Any, value: Any, known, show: Callable[[str], str] = str) -> str:
    """The hint of an unknown key: YAML's reading of ``{xmin:0.0}`` (no space after the
    colon: one key 'xmin:0.0' with no value) when the part before a colon is, or is close
    to, a known key; else the closest known key (as ``show`` names it); '' if neither."""
    key = str(key)
    fix = _colon_fix(key, known) if value is None else None
    if fix is not None:
        return f"; YAML read {key!r} as one key with no value: write {fix!r} (a space after the colon)"
    return did_you_mean(key, known, show)


def did_you_mean(text: Any, choices, show: Callable[[str], str] = str) -> str:
    """' (did you mean 'x'?)' for the choice closest to ``text``, '' if none is close."""
    close = _closest(text, choices)
    return f" (did you mean {show(close)!r}?)" if close is not None else ""


_KEY_COLON_VALUE = re.compile(r"^\s*(?:-\s+)?([A-Za-z_][\w.-]*):(?![\s/:])(\S.*)$")


def yaml_colon_hint(text: str, line: int | None = None) -> str:
    """For a YAML text that failed to parse (at 0-based ``line``, if known): '; line N
    'xmin:0.0' has no space after its colon (write 'xmin: 0.0')' for the last such
    'key:value' line at or before it (YAML reads it as one string, and the next line's
    'key: value' is then an error); '' if there is none."""
    lines = text.splitlines()
    last = len(lines) - 1 if line is None else min(line, len(lines) - 1)
    for n in range(last, -1, -1):
        m = _KEY_COLON_VALUE.match(lines[n])
        if m and not lines[n].lstrip().startswith("#"):
            key, value = m.group(1), m.group(2).strip()
            return (f"; line {n + 1} {lines[n].strip()!r} has no space after its colon "
                    f"(write {key + ': ' + value!r})")
    return ""


def build(cls: type, data: Any, path: str) -> Any:
    """Validate ``data`` against dataclass ``cls`` field by field."""
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        keys = sorted(public_keys(cls))
        fix = _colon_fix(data, keys) if isinstance(data, str) else None
        hint = (f"; YAML read {data!r} as a string: write {fix!r} (a space after the colon)"
                if fix is not None else "")
        raise ConfigError(path or "<config>", data, f"a mapping with keys {keys}{hint}")
    hints = typing.get_type_hints(cls)
    known = public_keys(cls)
    for key in data:
        if key not in known:
            hint = unknown_key_hint(key, data[key], known, lambda k: _join(path, k))
            raise ConfigError(_join(path, str(key)), data[key],
                              f"one of {sorted(known)}{hint}")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.metadata.get("internal") or f.name not in data:
            continue
        kpath = _join(path, f.name)
        kwargs[f.name] = _coerce(hints[f.name], data[f.name], kpath, f.metadata)
    obj = cls(**kwargs)
    check = getattr(obj, "_check", None)
    if check is not None:
        check(path)
    return obj


def _coerce(tp: Any, value: Any, path: str, meta: Mapping[str, Any]) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        (inner,) = [a for a in args if a is not type(None)]
        return _coerce(inner, value, path, meta)
    if dataclasses.is_dataclass(tp):
        return build(tp, value, path)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(path, value, f"a list ({_describe(tp)})")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, _join(path, i), {}) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(path, value, f"a list of {len(args)} numbers")
        return tuple(_coerce(a, v, _join(path, i), {}) for i, (a, v) in enumerate(zip(args, value)))
    if tp is float:
        if isinstance(value, str):
            value = _yaml11_float(value)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(path, value, f"a number{_range_text(meta)}{_unit_hint(value)}")
        value = float(value) + 0.0  # -0 is 0: one value, one record and one run path
        if not math.isfinite(value):
            raise ConfigError(path, value, f"a finite number{_range_text(meta)}")
    elif tp is int:
        if isinstance(value, str):
            number = _yaml11_float(value)
            value = number if isinstance(number, float) else value
        given = value  # shown as given: 1e+30, not the whole number it converts to
        if isinstance(value, bool) or not (
            isinstance(value, int) or (isinstance(value, float) and value.is_integer())
        ):
            raise ConfigError(path, value,
                              f"a whole number{_range_text(meta)}{_unit_hint(value)}")
        value = int(value)
        _check_rules(value, path, meta, given, "a whole number")
        return value
    elif tp is str:
        if not isinstance(value, str):
            raise ConfigError(path, value, "a string" + _choice_text(meta))
    elif tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, value, "true or false")
    _check_rules(value, path, meta)
    return value


def _unit_hint(value: Any) -> str:
    """' (a plain number in SI units: 0.1, not '0.1 m')' for a string that is a number
    followed by a unit; '' otherwise."""
    if not isinstance(value, str):
        return ""
    head = value.strip().split(" ")[0] if " " in value.strip() else value.strip()
    for cut in range(len(head), 0, -1):  # '0.1m' as well as '0.1 m'
        if isinstance(_yaml11_float(head[:cut]), float):
            return (f" (a plain number in SI units: {head[:cut]}, not {value!r}; the units "
                    "are in `sphlab keys`)")
    return ""


def _yaml11_float(text: str) -> Any:
    """YAML 1.1 reads ``1e-4`` (no dot) as a string; accept it as the number it means."""
    try:
        return float(text) if text.strip().lower().lstrip("+-") not in ("nan", "inf",
                                                                        "infinity") else text
    except ValueError:
        return text


def _check_rules(value: Any, path: str, meta: Mapping[str, Any], given: Any = None,
                 noun: str = "a number") -> None:
    """ConfigError unless ``value`` keeps the field's bounds and choices; the message
    shows ``given`` (the value as written, default ``value``) and asks for ``noun``."""
    shown = value if given is None else given
    ops = {
        "gt": lambda v, b: v > b,
        "ge": lambda v, b: v >= b,
        "lt": lambda v, b: v < b,
        "le": lambda v, b: v <= b,
    }
    for rule, test in ops.items():
        if rule in meta and not test(value, meta[rule]):
            raise ConfigError(path, shown, f"{noun}{_range_text(meta)}")
    if "choices" in meta and value not in meta["choices"]:
        raise ConfigError(path, shown, f"one of {list(meta['choices'])}")


def _range_text(meta: Mapping[str, Any]) -> str:
    words = {"gt": ">", "ge": ">=", "lt": "<", "le": "<="}
    parts = [f"{words[k]} {meta[k]}" for k in words if k in meta]
    return (" " + " and ".join(parts)) if parts else ""


def _choice_text(meta: Mapping[str, Any]) -> str:
    return f" (one of {list(meta['choices'])})" if "choices" in meta else ""


def _describe(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def to_plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {
            f.name: to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)
        }
    if isinstance(obj, tuple | list):
        return [to_plain(v) for v in obj]
    return obj


#: a UDUNITS symbol with its power, as the help texts write units: "m2", "s-2", "kg"
_UNIT_SYMBOL = re.compile(r"(?:m|s|kg|Hz|Pa|degree|1)(?:-?[0-9]+)?")


def field_units(meta: Mapping[str, Any]) -> str | None:
    """The units of a config field: its ``units`` rule, else the first parenthesised
    group of its help (up to a ';') made of unit symbols only ("(m2 s-2)",
    "(kg m-3; 2D, per unit depth)"); None when neither names them."""
    if "units" in meta:
        return str(meta["units"])
    for group in re.findall(r"\(([^()]*)\)", str(meta.get("help", ""))):
        head = group.split(";")[0].strip()
        if head and all(_UNIT_SYMBOL.fullmatch(t) for t in head.split()):
            return head
    return None


def key_metadata(cls: type, key: str) -> Mapping[str, Any] | None:
    """The metadata (help, rules) of the field a dotted ``key`` of config section ``cls``
    sets: "physics.kappa", "fluids.1.rho0" (an entry of a list of sections),
    "forcing.shake_amplitude.0" (a component: its field's); None for no such key."""
    found = key_field(cls, key)
    return found[0] if found is not None else None


def key_field(cls: type, key: str) -> tuple[Mapping[str, Any], Any] | None:
    """(metadata, type) of what a dotted ``key`` of config section ``cls`` sets: the
    field's metadata (of a component: its field's) and the type of the value the key
    takes ("forcing.shake_amplitude.0": float, Optional[X]: X); None for no such key."""
    tp: Any = cls
    meta: Mapping[str, Any] | None = None
    for part in key.split("."):
        tp = _unoptional(tp)
        if dataclasses.is_dataclass(tp):
            fields = {f.name: f for f in dataclasses.fields(tp)}
            if part not in fields or fields[part].metadata.get("internal"):
                return None
            meta = fields[part].metadata
            tp = typing.get_type_hints(tp)[part]
        elif typing.get_origin(tp) in (tuple, list) and part.isdigit():
            args = typing.get_args(tp)
            if typing.get_origin(tp) is list or (len(args) == 2 and args[1] is Ellipsis):
                tp = args[0]
            elif int(part) < len(args):
                tp = args[int(part)]
            else:
                return None
        else:
            return None
    return (meta, _unoptional(tp)) if meta is not None else None


def _unoptional(tp: Any) -> Any:
    """X of Optional[X] (X | None); any other type as it is."""
    args = [a for a in typing.get_args(tp) if a is not type(None)]
    if typing.get_origin(tp) in (typing.Union, types.UnionType) and len(args) == 1:
        return args[0]
    return tp


def number_of_text(tp: Any, value: Any) -> Any:
    """The number a text ``value`` is for a field of type ``tp`` (float or int), as
    :func:`build` reads it: "3000" -> 3000.0, "1e-4" -> 0.0001 (YAML 1.1 reads a 1e-4
    without a dot as text) for a float; "600" or "6e2" -> 600 for an int. Any other value
    (not text, not a number's text, another type) is returned as it is."""
    if not isinstance(value, str) or tp not in (float, int):
        return value
    number = _yaml11_float(value)
    if not isinstance(number, float) or not math.isfinite(number):
        return value
    if tp is int:  # (beyond 2**53 left as text: the loader's message shows it as given)
        return int(number) if number.is_integer() and abs(number) < 2**53 else value
    return number + 0.0


def describe_keys(cls: type, prefix: str = "") -> list[tuple[str, Any, str]]:
    """(dotted key, default, help) for every key of a config section, recursively."""
    rows = []
    defaults = cls()
    for f in dataclasses.fields(cls):
        if f.metadata.get("internal"):
            continue
        key = _join(prefix, f.name)
        value = getattr(defaults, f.name)
        if dataclasses.is_dataclass(value):
            rows.extend(describe_keys(type(value), key))
        else:
            rows.append((key, to_plain(value), f.metadata.get("help", "")))
    return rows
