"""Registry of scenarios: one module each, one :class:`~sphlab.scenarios.base.Scenario`
subclass per module, one line here.

The contract (every hook and its default) is on one page in
:mod:`sphlab.scenarios.base`. The registry is asked when a config is loaded
(:mod:`sphlab.load`) and when a run is planned (:mod:`sphlab.plan`); nothing asks it
after that.
"""

from __future__ import annotations

from sphlab.scenarios._lattice import InitialState
from sphlab.scenarios.balloon import Balloon
from sphlab.scenarios.base import Scenario
from sphlab.scenarios.circle import Circle
from sphlab.scenarios.dam_break import DamBreak
from sphlab.scenarios.jet import Jet
from sphlab.scenarios.tunnel import Tunnel

_REGISTRY: dict[str, Scenario] = {s.name: s for s in (
    DamBreak(), Circle(), Balloon(), Jet(), Tunnel())}


def scenario_names() -> tuple[str, ...]:
    return tuple(_REGISTRY)


def get_scenario(name: str) -> Scenario:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"unknown scenario {name!r}; expected one of {sorted(_REGISTRY)}") from None


__all__ = ["InitialState", "Scenario", "get_scenario", "scenario_names"]
