"""Registry of scenarios: one module each, with ``Params``, ``make_initial_state(cfg)``.

A scenario module provides
- a docstring (what it shows, reference, typical runtime),
- ``Params``: a frozen keyword-only dataclass of its own config section (the YAML section
  named after the scenario),
- ``make_initial_state(cfg) -> InitialState``: particles with seed masses, the initial
  lattice spacing and the area of each fluid,
- optionally ``box(cfg)`` (the hashing box, default the config's domain) and
  ``BOUNDARY`` (``"walls"`` by default, or ``"circle"``).
"""

from __future__ import annotations

from types import ModuleType

from sphlab.scenarios import balloon, circle, dam_break, jet, tunnel
from sphlab.scenarios._lattice import InitialState

_REGISTRY: dict[str, ModuleType] = {
    "dam_break": dam_break, "circle": circle, "balloon": balloon, "jet": jet,
    "tunnel": tunnel}


def hashing_box(cfg) -> tuple[float, float, float, float]:
    """(xmin, xmax, ymin, ymax) of the bins: the scenario's own box or the config domain."""
    module = get_scenario(cfg.scenario)
    if hasattr(module, "box"):
        return module.box(cfg)
    d = cfg.domain
    return (d.xmin, d.xmax, d.ymin, d.ymax)


def all_obstacles(cfg) -> tuple:
    """The config's obstacles plus those the scenario itself places (e.g. the tunnel's)."""
    module = get_scenario(cfg.scenario)
    extra = tuple(module.obstacles(cfg)) if hasattr(module, "obstacles") else ()
    return tuple(cfg.obstacles) + extra


def open_sides(cfg) -> tuple[bool, bool]:
    return tuple(getattr(get_scenario(cfg.scenario), "OPEN_SIDES", (False, False)))


def boundary_kind(cfg) -> str:
    return getattr(get_scenario(cfg.scenario), "BOUNDARY", "walls")


def scenario_names() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def get_scenario(name: str) -> ModuleType:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown scenario {name!r}; expected one of {sorted(_REGISTRY)}") from None


__all__ = ["InitialState", "all_obstacles", "boundary_kind", "open_sides", "get_scenario", "hashing_box", "scenario_names"]
