"""Run configuration: frozen, keyword-only dataclasses validated once, at the edge.

A run is described by a YAML mapping (``config/scenarios/*.yaml``) with the sections
below; every key has a default, so ``{}`` is a valid config (the default dam break).
``SimConfig.from_dict`` validates types, ranges and unknown keys and raises
:class:`ConfigError` naming the key path, the value and what was expected.

The numerical core never sees these objects: :mod:`sphlab.simulation` unpacks them to
scalars and arrays at the jit boundary.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import yaml


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range.

    The message always has the form ``<key.path>: got <value>; expected <what>``.
    """

    def __init__(self, path: str, value: Any, expected: str):
        self.path = path
        self.value = value
        self.expected = expected
        super().__init__(f"{path}: got {value!r}; expected {expected}")


def _spec(default: Any = dataclasses.MISSING, *, help: str, **rules: Any) -> Any:
    """A dataclass field with a help text and validation rules (gt, ge, lt, le, choices)."""
    meta = {"help": help, **rules}
    if isinstance(default, list | dict | tuple) or dataclasses.is_dataclass(default):
        value = default
        return field(default_factory=lambda: value, metadata=meta)
    return field(default=default, metadata=meta)


# --------------------------------------------------------------------------- sections


@dataclass(frozen=True, kw_only=True)
class DomainConfig:
    """The rectangular box [xmin, xmax] x [ymin, ymax] (m) with reflective walls."""

    xmin: float = _spec(0.0, help="left wall (m)")
    xmax: float = _spec(1.0, help="right wall (m)")
    ymin: float = _spec(0.0, help="floor (m)")
    ymax: float = _spec(1.0, help="ceiling (m)")

    def _check(self, path: str) -> None:
        if not self.xmax > self.xmin:
            raise ConfigError(f"{path}.xmax", self.xmax, f"a number > xmin = {self.xmin}")
        if not self.ymax > self.ymin:
            raise ConfigError(f"{path}.ymax", self.ymax, f"a number > ymin = {self.ymin}")

    @property
    def width(self) -> float:
        return self.xmax - self.xmin

    @property
    def height(self) -> float:
        return self.ymax - self.ymin


@dataclass(frozen=True, kw_only=True)
class FluidConfig:
    """One fluid; its index in ``fluids`` is the particle's ``fluid`` id."""

    name: str = _spec("water", help="label of the fluid")
    rho0: float = _spec(1000.0, help="rest density rho0 (kg m-3; 2D, per unit depth)", gt=0)


@dataclass(frozen=True, kw_only=True)
class PhysicsConfig:
    """Constants of the force law (seed Eq. 3-4)."""

    kappa: float = _spec(100.0, help="bulk modulus kappa of p = kappa (rho - rho0) (m2 s-2)", gt=0)
    mu: float = _spec(0.1, help="viscosity mu of the pairwise viscous term (seed units)", ge=0)
    gravity: tuple[float, float] = _spec(
        (0.0, -9.81), help="external acceleration g_ext = (gx, gy) (m s-2)"
    )


@dataclass(frozen=True, kw_only=True)
class WallConfig:
    """Reflective walls (seed Eq. 7-8)."""

    beta: float = _spec(0.75, help="damping of the normal velocity at a wall bounce", ge=0, le=1)


@dataclass(frozen=True, kw_only=True)
class ParticleConfig:
    """Resolution, smoothing length and mass rule."""

    n_particles: int | None = _spec(
        2500, help="target number of fluid particles (sets the spacing); or give spacing", gt=0
    )
    spacing: float | None = _spec(
        None, help="initial lattice spacing (m); overrides n_particles when given", gt=0
    )
    h: float | None = _spec(None, help="absolute smoothing length h (m); overrides h_factor", gt=0)
    h_factor: float = _spec(
        1.3, help="h as a multiple of the initial particle spacing (used when h is null); "
        "> 1, or the initial lattice has no neighbours", gt=1
    )
    max_particles: int | None = _spec(
        None, help="cap on N for scenarios with sources (jet, tunnel); null = 1.5 x the "
        "initial count (tunnel) / required (jet)", gt=0)
    mass: str = _spec(
        "normalize",
        help="mass rule: 'normalize' (mean initial density of each fluid = rho0) or "
        "'seed' (m = rho0 A / N)",
        choices=("normalize", "seed"),
    )

    def _check(self, path: str) -> None:
        if self.n_particles is None and self.spacing is None:
            raise ConfigError(f"{path}.n_particles", None, "a particle count when spacing is null")


@dataclass(frozen=True, kw_only=True)
class TimeConfig:
    """Time stepping (seed Eq. 5-6) and output schedule."""

    t_end: float = _spec(1.0, help="simulated time (s); at least one time step dt", gt=0)
    dt: float | None = _spec(
        None, help="time step (s); null = the CFL-type default of sphlab.default_dt", gt=0
    )
    cfl: float = _spec(
        0.25, help="safety factor C of the default dt (used when dt is null)", gt=0, le=1
    )
    save_every: int = _spec(50, help="steps between saved frames (1 = every step)", ge=1)


@dataclass(frozen=True, kw_only=True)
class StabilityConfig:
    """When a run is declared unstable (the run record gets status = unstable)."""

    max_density_ratio: float = _spec(
        3.0, help="unstable when some rho/rho0 exceeds this (particles collapsing)", gt=1
    )
    max_energy_growth: float | None = _spec(
        1.5,
        help="unstable when the total energy (kinetic + potential in g + internal) exceeds "
        "this factor times its initial value; null disables (use for forced or open flows)",
        gt=1,
    )
    energy_every: int = _spec(
        10, help="steps between energy checks (the total energy costs a logarithm per "
        "particle); the other checks run every step", ge=1
    )


@dataclass(frozen=True, kw_only=True)
class ObstacleConfig:
    """A solid obstacle inside the box: a rectangle, a disc or a polygon (m).

    A particle that ends a step inside is reflected across the nearest surface with the
    wall rule (normal position mirrored, normal velocity times -beta, tangential kept).
    """

    type: str = _spec("disc", help="'rectangle', 'disc' or 'polygon'",
                      choices=("rectangle", "disc", "polygon"))
    xmin: float | None = _spec(None, help="rectangle: left edge (m)")
    xmax: float | None = _spec(None, help="rectangle: right edge (m)")
    ymin: float | None = _spec(None, help="rectangle: bottom edge (m)")
    ymax: float | None = _spec(None, help="rectangle: top edge (m)")
    x: float | None = _spec(None, help="disc: centre x (m)")
    y: float | None = _spec(None, help="disc: centre y (m)")
    r: float | None = _spec(None, help="disc: radius (m)", gt=0)
    points: tuple[tuple[float, float], ...] | None = _spec(
        None, help="polygon: vertices [[x, y], ...] (m), at least 3, simple (no repeated "
        "vertex, no crossing or touching edges)")

    def _check(self, path: str) -> None:
        need = {"rectangle": ("xmin", "xmax", "ymin", "ymax"), "disc": ("x", "y", "r"),
                "polygon": ("points",)}[self.type]
        for key in need:
            if getattr(self, key) is None:
                raise ConfigError(f"{path}.{key}", None, f"a value for a {self.type} obstacle")
        others = {"xmin", "xmax", "ymin", "ymax", "x", "y", "r", "points"} - set(need)
        for key in sorted(others):
            if getattr(self, key) is not None:
                raise ConfigError(f"{path}.{key}", getattr(self, key),
                                  f"nothing: {key!r} is not a key of a {self.type} obstacle")
        if self.type == "rectangle":
            if not self.xmax > self.xmin:
                raise ConfigError(f"{path}.xmax", self.xmax, f"a number > xmin = {self.xmin}")
            if not self.ymax > self.ymin:
                raise ConfigError(f"{path}.ymax", self.ymax, f"a number > ymin = {self.ymin}")
        if self.type == "polygon":
            pts = self.points
            if len(pts) < 3:
                raise ConfigError(f"{path}.points", [list(p) for p in pts], "at least 3 vertices")
            area = 0.5 * sum(pts[i][0] * pts[i - 1][1] - pts[i - 1][0] * pts[i][1]
                             for i in range(len(pts)))
            if abs(area) < 1e-12:
                raise ConfigError(f"{path}.points", [list(p) for p in pts],
                                  "vertices enclosing a non-zero area")
            problem = _polygon_defect(pts)
            if problem:
                raise ConfigError(f"{path}.points", [list(p) for p in pts],
                                  f"a simple polygon ({problem})")

    def bounds(self) -> tuple[float, float, float, float]:
        if self.type == "rectangle":
            return (self.xmin, self.xmax, self.ymin, self.ymax)
        if self.type == "disc":
            return (self.x - self.r, self.x + self.r, self.y - self.r, self.y + self.r)
        xs = [p[0] for p in self.points]
        ys = [p[1] for p in self.points]
        return (min(xs), max(xs), min(ys), max(ys))


def _polygon_defect(pts) -> str:
    """Why the closed polygon pts is not simple ('' if it is): a zero-length edge (a
    repeated vertex), or two edges that touch or cross (adjacent edges may only share
    their common vertex)."""
    n = len(pts)
    edges = [(pts[i], pts[(i + 1) % n]) for i in range(n)]
    for i, (a, b) in enumerate(edges):
        if a[0] == b[0] and a[1] == b[1]:
            return f"vertices {i} and {(i + 1) % n} coincide"

    def orient(p, q, r):
        v = (q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0])
        return (v > 0) - (v < 0)

    def on_segment(p, q, r):  # r on segment pq, given the three are collinear
        return (min(p[0], q[0]) <= r[0] <= max(p[0], q[0])
                and min(p[1], q[1]) <= r[1] <= max(p[1], q[1]))

    def touch(a, b, c, d):
        o1, o2, o3, o4 = orient(a, b, c), orient(a, b, d), orient(c, d, a), orient(c, d, b)
        if o1 != o2 and o3 != o4 and 0 not in (o1, o2, o3, o4):
            return True
        return ((o1 == 0 and on_segment(a, b, c)) or (o2 == 0 and on_segment(a, b, d))
                or (o3 == 0 and on_segment(c, d, a)) or (o4 == 0 and on_segment(c, d, b)))

    for i in range(n):
        for j in range(i + 1, n):
            a, b = edges[i]
            c, d = edges[j]
            if j == i + 1 or (i == 0 and j == n - 1):  # neighbours share one vertex
                shared = b if j == i + 1 else a
                far = d if j == i + 1 else c
                near_end = a if j == i + 1 else b
                # they may only meet at the shared vertex: the far end of one must not
                # lie on the other, and they must not fold back onto each other
                if orient(near_end, shared, far) == 0 and (
                        on_segment(near_end, shared, far) or on_segment(shared, far, near_end)):
                    return f"edges {i} and {j} overlap"
                continue
            if touch(a, b, c, d):
                return f"edges {i} and {j} cross or touch"
    return ""


@dataclass(frozen=True, kw_only=True)
class ForcingConfig:
    """Time-dependent external acceleration (added to physics.gravity):

        g(t) = g_0 + A sin(2 pi f t),  g_0 = physics.gravity before switch_time, then
        gravity_after (a switched or tilted gravity).
    """

    shake_amplitude: tuple[float, float] = _spec(
        (0.0, 0.0), help="A = (Ax, Ay) of the shaking (m s-2); (0, 0) = no shaking")
    shake_frequency: float = _spec(1.0, help="f of the shaking (Hz)", gt=0)
    switch_time: float | None = _spec(
        None, help="time (s) at which gravity becomes gravity_after; null = never", ge=0)
    gravity_after: tuple[float, float] = _spec(
        (0.0, -9.81), help="gravity (m s-2) after switch_time")

    @property
    def time_dependent(self) -> bool:
        return self.switch_time is not None or any(a != 0 for a in self.shake_amplitude)


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """A whole run. ``params`` holds the section of the chosen scenario."""

    scenario: str = _spec("dam_break", help="scenario name (see `sphlab scenarios`)")
    domain: DomainConfig = _spec(DomainConfig(), help="the box")
    fluids: tuple[FluidConfig, ...] = _spec((FluidConfig(),), help="list of fluids")
    physics: PhysicsConfig = _spec(PhysicsConfig(), help="force law")
    walls: WallConfig = _spec(WallConfig(), help="walls")
    particles: ParticleConfig = _spec(ParticleConfig(), help="resolution and mass")
    time: TimeConfig = _spec(TimeConfig(), help="time stepping")
    stability: StabilityConfig = _spec(StabilityConfig(), help="instability detection")
    obstacles: tuple[ObstacleConfig, ...] = _spec((), help="solid obstacles inside the box")
    forcing: ForcingConfig = _spec(ForcingConfig(), help="time-dependent external forcing")
    params: Any = field(default=None, metadata={"help": "scenario section", "internal": True})

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None) -> SimConfig:
        """Validate a plain mapping (e.g. parsed YAML) into a SimConfig."""
        from sphlab.scenarios import get_scenario, scenario_names

        data = dict(data or {})
        name = data.get("scenario", "dam_break")
        if not isinstance(name, str) or name not in scenario_names():
            raise ConfigError("scenario", name, f"one of {sorted(scenario_names())}")
        scenario = get_scenario(name)
        section = data.pop(name, None)
        others = set(data) - {f.name for f in dataclasses.fields(cls) if f.name != "params"}
        if others:
            key = sorted(others)[0]
            expected = (
                f"a section named after the scenario ({name!r})"
                if key in scenario_names()
                else f"one of {sorted(_public_keys(cls) | {name})}"
            )
            raise ConfigError(key, data[key], expected)
        cfg = _build(cls, data, "")
        params = _build(scenario.Params, section or {}, name)
        if not cfg.fluids:
            raise ConfigError("fluids", [], "at least one fluid")
        names = [f.name for f in cfg.fluids]
        for i, fl in enumerate(cfg.fluids):
            if not fl.name or "," in fl.name or names.index(fl.name) != i:
                raise ConfigError(f"fluids[{i}].name", fl.name,
                                  "a unique, non-empty name without commas")
        cfg = dataclasses.replace(cfg, params=params)
        check = getattr(params, "_check_against", None)
        if check is not None:
            check(cfg, name)
        bx0, bx1, by0, by1 = scenario.box(cfg) if hasattr(scenario, "box") else (
            cfg.domain.xmin, cfg.domain.xmax, cfg.domain.ymin, cfg.domain.ymax)
        for i, ob in enumerate(cfg.obstacles):
            x0, x1, y0, y1 = ob.bounds()
            if x0 < bx0 or x1 > bx1 or y0 < by0 or y1 > by1:
                raise ConfigError(f"obstacles[{i}]", {k: v for k, v in _to_plain(ob).items()
                                                      if v is not None},
                                  f"an obstacle inside the domain [{bx0}, {bx1}] x "
                                  f"[{by0}, {by1}] (its extent is [{x0:g}, {x1:g}] x "
                                  f"[{y0:g}, {y1:g}])")
        side = min(bx1 - bx0, by1 - by0)
        sp = cfg.particles.spacing
        if sp is not None and not sp < side:
            raise ConfigError("particles.spacing", sp,
                              f"a spacing smaller than the domain's shorter side ({side:g} m)")
        used = getattr(scenario, "fluids_used", None)
        if used is not None and used(cfg) < len(cfg.fluids):
            raise ConfigError("fluids", [f.name for f in cfg.fluids],
                              f"{used(cfg)} fluid(s): scenario {name!r} with these settings "
                              f"uses only the first {used(cfg)}")
        return cfg

    def to_dict(self) -> dict[str, Any]:
        """The resolved config as plain data (round-trips through from_dict)."""
        out = _to_plain(self)
        out.pop("params")
        out[self.scenario] = _to_plain(self.params)
        return out

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)


# --------------------------------------------------------------------------- loading


def load_config(path: str | None = None, overrides: list[str] | tuple[str, ...] = ()) -> SimConfig:
    """Read a YAML file (or start from the defaults), apply ``key=value`` overrides, validate.

    Overrides use dotted keys for nested sections (``physics.kappa=300``); values are
    parsed as YAML scalars (``time.dt=1e-4``, ``physics.gravity=[0, -9.81]``).
    """
    data: dict[str, Any] = {}
    if path is not None:
        with open(path, encoding="utf-8") as fh:
            try:
                loaded = yaml.safe_load(fh)
            except yaml.YAMLError as exc:
                raise ConfigError(str(path), "<unparsable YAML>", f"valid YAML ({exc})") from None
        if loaded is None:
            loaded = {}
        if not isinstance(loaded, dict):
            raise ConfigError(str(path), loaded, "a YAML mapping at the top level")
        data = loaded
    for item in overrides:
        apply_override(data, item)
    return SimConfig.from_dict(data)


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
    node: Any = data
    parts = key.split(".")
    for depth, part in enumerate(parts):
        where = ".".join(parts[: depth + 1])
        last = depth == len(parts) - 1
        if isinstance(node, list):  # list entries by index: fluids.1.rho0
            if not part.isdigit() or int(part) >= len(node):
                raise ConfigError(where, part, f"an index below {len(node)} of the list")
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
            if part == "fluids":
                child = [{"name": "water", "rho0": 1000.0}]
            else:
                child = {}
            node[part] = child
        node = child


# --------------------------------------------------------------------------- machinery


def _public_keys(cls: type) -> set[str]:
    return {f.name for f in dataclasses.fields(cls) if not f.metadata.get("internal")}


def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def _build(cls: type, data: Any, path: str) -> Any:
    """Validate ``data`` against dataclass ``cls`` field by field."""
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(path or "<config>", data, f"a mapping with keys {sorted(_public_keys(cls))}")
    hints = typing.get_type_hints(cls)
    known = _public_keys(cls)
    for key in data:
        if key not in known:
            raise ConfigError(_join(path, str(key)), data[key], f"one of {sorted(known)}")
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
        return _build(tp, value, path)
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
            raise ConfigError(path, value, f"a number{_range_text(meta)}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(path, value, f"a finite number{_range_text(meta)}")
    elif tp is int:
        if isinstance(value, str):
            number = _yaml11_float(value)
            value = number if isinstance(number, float) else value
        if isinstance(value, bool) or not (
            isinstance(value, int) or (isinstance(value, float) and value.is_integer())
        ):
            raise ConfigError(path, value, f"a whole number{_range_text(meta)}")
        value = int(value)
    elif tp is str:
        if not isinstance(value, str):
            raise ConfigError(path, value, "a string" + _choice_text(meta))
    elif tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(path, value, "true or false")
    _check_rules(value, path, meta)
    return value


def _yaml11_float(text: str) -> Any:
    """YAML 1.1 reads ``1e-4`` (no dot) as a string; accept it as the number it means."""
    try:
        return float(text) if text.strip().lower().lstrip("+-") not in ("nan", "inf",
                                                                        "infinity") else text
    except ValueError:
        return text


def _check_rules(value: Any, path: str, meta: Mapping[str, Any]) -> None:
    ops = {
        "gt": lambda v, b: v > b,
        "ge": lambda v, b: v >= b,
        "lt": lambda v, b: v < b,
        "le": lambda v, b: v <= b,
    }
    for rule, test in ops.items():
        if rule in meta and not test(value, meta[rule]):
            raise ConfigError(path, value, f"a number{_range_text(meta)}")
    if "choices" in meta and value not in meta["choices"]:
        raise ConfigError(path, value, f"one of {list(meta['choices'])}")


def _range_text(meta: Mapping[str, Any]) -> str:
    words = {"gt": ">", "ge": ">=", "lt": "<", "le": "<="}
    parts = [f"{words[k]} {meta[k]}" for k in words if k in meta]
    return (" " + " and ".join(parts)) if parts else ""


def _choice_text(meta: Mapping[str, Any]) -> str:
    return f" (one of {list(meta['choices'])})" if "choices" in meta else ""


def _describe(tp: Any) -> str:
    return getattr(tp, "__name__", str(tp))


def _to_plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj):
        return {
            f.name: _to_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)
        }
    if isinstance(obj, tuple | list):
        return [_to_plain(v) for v in obj]
    return obj


def describe_keys(cls: type = SimConfig, prefix: str = "") -> list[tuple[str, Any, str]]:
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
            rows.append((key, _to_plain(value), f.metadata.get("help", "")))
    return rows
