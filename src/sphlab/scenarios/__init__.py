"""Registry of scenarios: one module each, with ``Params``, ``make_initial_state(cfg)``.

A scenario module provides
- a docstring (what it shows, reference, typical runtime),
- ``Params``: a frozen keyword-only dataclass of its own config section (the YAML section
  named after the scenario),
- ``make_initial_state(cfg) -> InitialState``: particles with seed masses, the initial
  lattice spacing and the area of each fluid.
"""

from __future__ import annotations

from types import ModuleType

from sphlab.scenarios import dam_break
from sphlab.scenarios._lattice import InitialState

_REGISTRY: dict[str, ModuleType] = {"dam_break": dam_break}


def scenario_names() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def get_scenario(name: str) -> ModuleType:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown scenario {name!r}; expected one of {sorted(_REGISTRY)}") from None


__all__ = ["InitialState", "get_scenario", "scenario_names"]
