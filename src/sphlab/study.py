"""Sweeps as data: the kinds of sweep a study may hold, Paramspace points, and the
resolution of every point with sphlab's own config loader.

A study is a mapping ``{sweep name: spec}`` (the ``sweeps`` section of a workflow config).
A spec names a scenario config, fixed overrides (``set``), a grid of literal values and a
``kind``; the kind decides which figures the sweep gets and which report section it
fills. :data:`KINDS` is the one table the workflow, the figure script and the report read:
a new kind is one :class:`Kind` entry plus its figure functions (``sphlab.plotting``) and
its report section (``sphlab.report``).

:func:`check_study` resolves every point of every sweep with :func:`sphlab.load_config`
(the scenario file, then ``set``, then the grid value, exactly as ``sphlab run --set``
gets them) and checks what each kind needs, so that a bad study fails before the first
job with a message naming the sweep, the point, the key, the value and what was expected.

This module imports only the config layer at import time (no numba, xarray or
matplotlib): the workflow calls it while Snakemake builds the DAG. :func:`check_study`
also resolves each point's run plan up to the mass rule (:func:`sphlab.plan.run_size`,
numpy only) to check its derived quantities and to know its work, the particle-steps
that order the runs, and the memory and time its job asks a scheduler for
(:func:`run_memory_mb`, :func:`run_minutes`).
"""

from __future__ import annotations

import io
import json
import math
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

SEP = "~"  # Paramspace's separator between a parameter's name and its value

# ------------------------------------------------------------------------ study files


class StudyFileError(ValueError):
    """A study or config file that cannot be read as written: names the file, the line
    and the key."""


def read_yaml(path: str) -> Any:
    """The YAML file at ``path``, refusing a key given twice in one mapping (PyYAML, and
    so Snakemake, would keep the last one silently: a second sweep of the same name
    replacing the first, a second grid entry of the same name its twin)."""
    import yaml

    from sphlab.load import strict_loader

    class _Strict(strict_loader(lambda key, line, first: StudyFileError(
            f"{path}, line {line}: key {key!r} given twice in one mapping (first on line "
            f"{first}); expected each key once"))):
        pass

    # YAML 1.2 numbers with an exponent that YAML 1.1 leaves as strings (1e3, 2.5e-4:
    # 1.1 wants a dot and a signed exponent); quoted, they stay strings
    _Strict.add_implicit_resolver("tag:yaml.org,2002:float", _YAML11_MISSED_FLOAT,
                                  list("-+0123456789."))
    with open(path) as fh:
        text = fh.read()
    stream = io.StringIO(text)
    stream.name = str(path)  # what YAML's messages name
    try:
        return yaml.load(stream, Loader=_Strict)
    except yaml.YAMLError as err:
        from sphlab.spec import yaml_colon_hint

        mark = getattr(err, "problem_mark", None)
        hint = yaml_colon_hint(text, mark.line if mark is not None else None)
        raise StudyFileError(f"{path}: not valid YAML ({err}){hint}") from None


_YAML11_MISSED_FLOAT = re.compile(r"^[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)[eE][-+]?[0-9]+$")


def with_layers(config: Mapping[str, Any], layers: list[Any],
                overrides: Mapping[str, Any]) -> dict:
    """``config`` with the --configfile ``layers`` as :func:`read_yaml` parsed them, then
    the --config ``overrides``, merged over it in order (as Snakemake merges them). The
    layers replace Snakemake's own parse of the same files, which reads ``1e3`` as a
    string (YAML 1.1): ``values: [100.0, 1e2]`` would be a float and a string, two
    points of one run, and the tables could not sort them."""
    import copy

    from snakemake.utils import update_config

    merged = copy.deepcopy(dict(config))
    for layer in [*layers, overrides]:
        if isinstance(layer, Mapping):
            update_config(merged, copy.deepcopy(dict(layer)))
    return merged


def check_config_files(paths: list[str]) -> list[Any]:
    """Parse each --configfile strictly (:func:`read_yaml`) and refuse a sweep named in
    two of them (Snakemake would merge the two into one sweep of both grids). Returns the
    parsed files, in order."""
    parsed, where = [], {}
    for path in paths:
        data = read_yaml(path) or {}
        parsed.append(data)
        for name in (data.get("sweeps") or {}) if isinstance(data, Mapping) else ():
            if name in where:
                raise StudyFileError(f"{path}: sweeps.{name}: also in {where[name]}; "
                                     "expected each sweep in one config file")
            where[name] = path
    return parsed


#: the workflow's own folders (sources, inputs, tools' state): no results inside them
WORKFLOW_FOLDERS = (".git", ".snakemake", ".venv", "benchmarks", "config", "data", "docs",
                    "profiles", "report", "scripts", "src", "tests", "workflow")


def check_results_folder(results: Any, workdir: str = ".") -> None:
    """Refuse a ``results`` folder the study cannot write its outputs under: empty (the
    outputs would go to the file system's root), the root, the workflow's own directory
    or one above it (it would mix the outputs with the sources), one of the workflow's
    own folders or a folder inside one (:data:`WORKFLOW_FOLDERS`), a symbolic link to
    nothing on its way, an existing path that is not a directory, or a folder still to
    make whose nearest existing directory cannot be written (an existing folder is not
    probed: read-only commands on a study someone else ran stay open)."""
    import os
    import tempfile
    from pathlib import Path

    def refuse(expected: str) -> None:
        raise StudyFileError(f"results: got {results!r}; expected {expected}")

    if not isinstance(results, str) or not results.strip():
        refuse("a folder for the study's outputs (a non-empty path; the default is "
               "'results')")
    if "\\" in results:
        refuse("a path without '\\' (the netCDF library refuses a record whose path "
               "holds one)")
    here = Path(workdir).resolve()
    try:
        where = (here / results).resolve()
    except (RuntimeError, OSError) as err:  # a loop of symbolic links (Python 3.11)
        refuse(f"a folder a path can reach ({err})")
    if where == Path(where.anchor) or where == here or where in here.parents:
        refuse(f"a folder of its own for the study's outputs, not {str(where)!r}, which "
               "holds the workflow (or is the file system's root)")
    for name in WORKFLOW_FOLDERS:
        own = (here / name).resolve()
        if where == own or own in where.parents:
            refuse(f"a folder of its own for the study's outputs, not inside the "
                   f"workflow's folder {name!r} (its sources, inputs or tools' state); "
                   "e.g. 'results_my_study'")
    given = Path(os.path.abspath(here / results))  # as written: its links not followed
    for part in (given, *given.parents):
        if os.path.islink(part) and not os.path.exists(part):
            refuse(f"a folder; {str(part)!r} is a symbolic link to nothing "
                   f"({os.readlink(part)!r})")
    if where.is_dir():  # an existing folder: read-only commands (-n, --summary) stay open
        return
    probe = where
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir():
        refuse(f"a folder; {str(probe)!r} exists and is not a directory")
    try:  # a folder made and removed: permissions alone say yes to root, or in /proc
        os.rmdir(tempfile.mkdtemp(prefix=".sphlab-probe-", dir=probe))
    except OSError as err:
        refuse(f"a folder this user can make; {str(probe)!r} cannot be written "
               f"({err.strerror})")


def check_schema(config: Mapping[str, Any], schema_path: str, files: list[str]) -> None:
    """Refuse a study config that ``schema_path`` (JSON Schema, YAML) does not allow, with
    one StudyFileError naming the key (dotted), the value and what was expected, and for
    an unknown key the keys allowed there (the closest first); ``files``: where the
    config came from, for the message. (Snakemake's own check prints the whole schema.)"""
    import jsonschema
    import yaml

    with open(schema_path) as fh:
        schema = yaml.safe_load(fh)
    validator = jsonschema.validators.validator_for(schema)(schema)
    err = jsonschema.exceptions.best_match(validator.iter_errors(config))
    if err is None:
        return
    outer = err  # a value that fits none of a oneOf's forms: the property's own words
    while outer.parent is not None:
        outer = outer.parent
        if outer.validator in ("oneOf", "anyOf") and "description" in outer.schema:
            err = outer
            break
    where = ".".join(str(p) for p in err.absolute_path) or "the study config"
    source = f" (from {', '.join(files)})" if files else ""
    if err.validator == "additionalProperties" and isinstance(err.instance, Mapping):
        allowed = sorted((err.schema.get("properties") or {}))
        for key in err.instance:
            if key not in allowed:
                from sphlab.spec import unknown_key_hint

                hint = unknown_key_hint(key, err.instance[key], allowed)
                raise StudyFileError(f"{where}: unknown key {key!r}{source}; expected one "
                                     f"of {allowed}{hint}")
    if err.validator == "required":
        missing = [k for k in err.validator_value if k not in err.instance]
        raise StudyFileError(f"{where}: {missing[0]!r} is missing{source}; expected a "
                             f"mapping with {' and '.join(map(repr, err.validator_value))}")
    expected = {
        "type": lambda v: f"a value of type {' or '.join(v) if isinstance(v, list) else v}",
        "minimum": lambda v: f"a number >= {v}", "maximum": lambda v: f"a number <= {v}",
        "exclusiveMinimum": lambda v: f"a number > {v}",
        "minItems": lambda v: f"a list of at least {v} item{'s' * (v != 1)}",
        "maxItems": lambda v: f"a list of at most {v} items",
        "minProperties": lambda v: f"at least {v} entr{'ies' if v != 1 else 'y'}",
        "enum": lambda v: f"one of {v}" + _did_you_mean(err.instance, v),
        "pattern": lambda v: f"a name matching {v} (lower case, digits and _)",
        "oneOf": lambda v: err.schema["description"],
        "anyOf": lambda v: err.schema["description"],
    }.get(err.validator, lambda v: err.message)(err.validator_value)
    value = repr(err.instance)
    value = value if len(value) <= 120 else value[:117] + "..."
    raise StudyFileError(f"{where}: got {value}{source}; expected {expected}")


def _did_you_mean(value: Any, choices) -> str:
    from sphlab.spec import did_you_mean

    return did_you_mean(value, choices) if isinstance(value, str) else ""


def check_one_study_source(layers: list[Any], files: list[str],
                           overrides: Mapping[str, Any]) -> None:
    """Refuse a ``study`` file given (--config study=..., or in a --configfile) beside a
    --configfile that has ``sweeps:``: those sweeps are the study, and the study file
    would be ignored without a word. ``layers``: the parsed --configfiles, ``files``
    their paths; ``overrides``: the --config values."""
    with_sweeps = [f for f, layer in zip(files, layers, strict=True)
                   if isinstance(layer, Mapping) and "sweeps" in layer]
    if not with_sweeps:
        return
    given = [("--config", overrides["study"])] if "study" in overrides else []
    given += [(f, layer["study"]) for f, layer in zip(files, layers, strict=True)
              if isinstance(layer, Mapping) and "study" in layer]
    if given:
        where, value = given[0]
        raise StudyFileError(f"study: got {value!r} (from {where}); expected no study file "
                             f"beside the sweeps: of {', '.join(with_sweeps)}, which are the "
                             "study (give the study file with --configfile instead, or drop "
                             "one of the two)")


def with_study_file(config: dict, path: str, layers: list[Any],
                    overrides: Mapping[str, Any]) -> dict:
    """The config with the study file at ``path`` read in: its ``sweeps`` and every other
    setting it gives (``results``, ``movies``, ...), above config/config.yaml but below
    the --configfile ``layers`` and the --config ``overrides`` (so a command line still
    wins)."""
    try:
        data = read_yaml(path) or {}
    except OSError as err:
        raise StudyFileError(f"study: got {path!r}; expected a readable study file "
                             f"({err.strerror})") from None
    if not isinstance(data, Mapping):
        raise StudyFileError(f"{path}: got a {type(data).__name__}; expected a mapping "
                             "with sweeps:")
    merged = with_layers(config, [data, *layers], overrides)
    merged["sweeps"] = data.get("sweeps")
    return merged


# ------------------------------------------------------------------------ points


def parse_point(point: str, typed: bool = False) -> dict[str, Any]:
    """``{name: value}`` of a Paramspace path such as ``kappa~100.0/mu~0.1``.

    Values are the strings of the path; with ``typed=True`` numbers become floats (the
    form the sweep tables use). A part without ``~`` is a ValueError naming it.
    """
    out: dict[str, Any] = {}
    for part in point.split("/"):
        if SEP not in part:
            raise ValueError(f"point {point!r}: part {part!r} is not name{SEP}value")
        name, value = part.split(SEP, 1)
        if typed:
            try:
                value = float(value)
            except ValueError:
                pass
        out[name] = value
    return out


DIMENSIONLESS = ("1", "")  # grid units shown as none in legends and titles


def param_label(name: str, value: Any, grid_entry: Mapping[str, Any] | None = None) -> str:
    """``name = value [unit]`` for figure legends and movie titles; a grid entry may set
    ``label`` (an empty label shows the value alone) and ``unit`` (a dimensionless "1"
    is not shown: 'wall damping = 1.0', not 'wall damping = 1.0 1')."""
    entry = grid_entry or {}
    label = entry.get("label", name)
    unit = entry.get("unit")
    text = f"{label} = {value}" if label else f"{value}"
    return f"{text} {unit}" if unit and str(unit).strip() not in DIMENSIONLESS else text


def _key_field(key: str):
    """(metadata, type) of config key ``key`` (:func:`sphlab.spec.key_field`), a
    scenario's own keys included ("dam_break.width"); None for no such key."""
    from sphlab.config import SimConfig
    from sphlab.scenarios import get_scenario, scenario_names
    from sphlab.spec import key_field

    head, _, rest = str(key).partition(".")
    if head in scenario_names():
        return key_field(get_scenario(head).Params, rest) if rest else None
    return key_field(SimConfig, str(key))


def key_units(key: str) -> str | None:
    """The units of config key ``key``: declared with the field (``units=``), else from
    its help text (the parenthesised units `sphlab keys` shows): "physics.kappa" ->
    "m2 s-2", "jet.angle" -> "degree"; None for a key without (a name, a choice)."""
    from sphlab.spec import field_units

    found = _key_field(key)
    return field_units(found[0]) if found is not None else None


def with_numbers_read(sweeps: Mapping[str, Any]) -> dict[str, Any]:
    """The sweeps with each grid value that is the text of a number, for a key that takes
    a number, replaced by that number, as the config loader reads it
    (:func:`sphlab.spec.number_of_text`): a quoted "3000" or a 1e3 (text in YAML 1.1)
    for physics.kappa is 3000.0 or 1000.0, so a value has one spelling in a run's path
    (``kappa~3000.0``, as for 3000.0), in sweep.nc and in the tables, and a value given
    twice in two spellings is found as the same point. Other values, and sweeps or grid
    entries of another shape (refused later, by name), are kept as they are."""
    from sphlab.spec import number_of_text

    def read(entry):
        values = entry.get("values")
        found = _key_field(entry.get("key", "")) if isinstance(values, list) else None
        if found is None:
            return entry
        return {**entry, "values": [number_of_text(found[1], v) for v in values]}

    return _with_grid_entries(sweeps, read)


def _with_grid_entries(sweeps: Mapping[str, Any], change) -> dict[str, Any]:
    """The sweeps (copied) with each grid entry that is a mapping replaced by
    ``change(entry)``; sweeps and entries of another shape are kept as they are (the
    study's checks refuse them, by name)."""
    out: dict[str, Any] = {}
    for name, spec in sweeps.items():
        grid = spec.get("grid") if isinstance(spec, Mapping) else None
        if not isinstance(grid, Mapping):
            out[name] = dict(spec) if isinstance(spec, Mapping) else spec
            continue
        out[name] = {**spec, "grid": {dim: change(entry) if isinstance(entry, Mapping)
                                      else entry for dim, entry in grid.items()}}
    return out


def with_key_units(sweeps: Mapping[str, Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    """The sweeps with a ``unit`` in every grid entry that has none and whose key has
    units (:func:`key_units`): the swept coordinates of sweep.nc, the axes and the legends
    then carry them without the study having to repeat them. A grid entry's own ``unit``
    is kept."""

    def with_unit(entry):
        units = key_units(entry.get("key", ""))
        return {**entry, "unit": units} if units is not None and "unit" not in entry else entry

    return _with_grid_entries(sweeps, with_unit)


def point_label(point: str, grid: Mapping[str, Any]) -> str:
    """The legend label of a point: its parameters' labels joined by commas."""
    return ", ".join(param_label(n, v, grid.get(n)) for n, v in parse_point(point).items())


def run_overrides(spec: Mapping[str, Any], point: str) -> list[str]:
    """The ``key=value`` overrides of one run: the sweep's ``set``, then its grid point.

    The one definition used by the simulate rule (as ``--set`` arguments) and by the
    DAG-time check, so what is checked is what runs.
    """
    sets = [f"{k}={json.dumps(v)}" for k, v in (spec.get("set") or {}).items()]
    grid = spec["grid"]
    for name, value in parse_point(point).items():
        sets.append(f"{grid[name]['key']}={value}")
    return sets


def points(spec: Mapping[str, Any]) -> list[str]:
    """The Paramspace paths of a sweep (grid order, last parameter fastest).

    snakemake.utils.Paramspace makes them (the workflow's paths), so this needs snakemake.
    """
    from snakemake.utils import Paramspace

    return list(Paramspace(grid_frame(spec)).instance_patterns)


def grid_frame(spec: Mapping[str, Any]):
    """The grid as a DataFrame, one row per point (the Cartesian product)."""
    import pandas as pd

    grid = spec["grid"]
    names = list(grid)
    index = pd.MultiIndex.from_product([grid[n]["values"] for n in names], names=names)
    return index.to_frame(index=False)


# ------------------------------------------------------------------------ kinds


@dataclass(frozen=True)
class Figure:
    """One figure a kind draws per sweep: ``figures/<sweep>/<name>.png|pdf``.

    ``draw`` names the function in :mod:`sphlab.plotting` that takes a
    :class:`SweepData` and returns a matplotlib Figure; ``needs`` the inputs it reads:
    ``sweep`` (sweep.nc), ``summary`` (the sweep's summary.csv), ``analyses`` (per-run
    time series), ``runs`` (run records), ``validation`` (validation_points.csv),
    ``experiment`` (the Martin & Moyce tables).
    """

    name: str
    draw: str
    needs: tuple[str, ...]
    caption: str


@dataclass(frozen=True)
class Kind:
    """What a kind of sweep is: its figures, its report section, what it requires.

    ``run_figure``: a figure drawn once per run of the sweep,
    ``figures/<sweep>/<name>/<point>.png`` (its ``draw`` takes the data and the point);
    ``grid_keys``: config keys the grid must sweep (e.g. ``walls.beta``);
    ``scenarios``: the scenarios it applies to (None: any); ``max_dims``: at most this
    many swept parameters; ``options``: the kind's options with their defaults
    (``options:`` of a sweep); ``report_needs``: inputs of its report section besides
    the sweep table (``analyses``, ``validation``: validation.csv; a figure's
    ``validation`` need: validation_points.csv).
    """

    name: str
    doc: str
    figures: tuple[Figure, ...]
    grid_keys: tuple[str, ...] = ()
    scenarios: tuple[str, ...] | None = None
    max_dims: int | None = None
    min_fluids: int = 1
    options: Mapping[str, Any] = field(default_factory=dict)
    report_needs: tuple[str, ...] = ()
    run_figure: Figure | None = None


_CURVES = ("Kinetic and total energy against time, one curve per value of the swept "
           "parameter (the other at its slice value); dotted curves are runs that became "
           "unstable (they stop at the failing step).")

KINDS: dict[str, Kind] = {k.name: k for k in (
    Kind("validation", "dam-break front and residual height against Martin & Moyce (1952)",
         (Figure("validation_front", "fig_validation_front", ("analyses", "experiment"),
                 "Dam-break front Z = x_f/a (cell edge, cells of 2 spacings) against T = t "
                 "sqrt(2g/a), raw and with the simulation delayed by the gate shift, against "
                 "Martin & Moyce (1952) Table 2."),
          Figure("validation_height", "fig_validation_height", ("analyses", "experiment"),
                 "Residual height H = h/2a against tau = t sqrt(g/a), raw and shifted, "
                 "against Martin & Moyce (1952) Table 6; the axis reaches the largest "
                 "simulated H (dotted: H = 1)."),
          Figure("validation_error", "fig_validation_error", ("analyses", "validation"),
                 "Differences Z_sim - Z_exp and H_sim - H_exp at the experimental points, "
                 "raw and gate-shifted.")),
         scenarios=("dam_break",), report_needs=("validation",),
         run_figure=Figure("validation_error", "fig_validation_error_run", ("validation",),
                           "Difference between one simulated run and Martin & Moyce "
                           "(1952) at the experimental points (Z in Table 2, H in Table "
                           "6), raw and gate-shifted.")),
    Kind("stability", "behaviour and stability over kappa x mu at a fixed dt",
         (Figure("stability_map", "fig_stability_map", ("summary",),
                 "Status of every run over kappa x mu at a fixed dt, with the failing time "
                 "of the unstable runs; dashed: the sound-speed limit c dt / h = 1 (c = "
                 "sqrt(kappa)); dotted: the viscous limit 10 mu dt / (rho0 h^2) = 1."),
          Figure("energy_by_kappa", "fig_energy_by_kappa", ("sweep",), _CURVES),
          Figure("energy_by_mu", "fig_energy_by_mu", ("sweep",), _CURVES),
          Figure("compressibility_by_kappa", "fig_compressibility_by_kappa", ("sweep",),
                 "Maximum and mean compressibility abs(rho/rho0 - 1) against time by kappa at the "
                 "mu slice.")),
         grid_keys=("physics.kappa", "physics.mu"), max_dims=2,
         options={"kappa_slice_mu": None, "mu_slice_kappa": None}),
    Kind("walls", "energy lost at the walls against the damping beta",
         (Figure("energy_by_beta", "fig_energy_by_beta", ("sweep",), _CURVES),
          Figure("wall_losses", "fig_wall_losses", ("summary",),
                 "Fraction of the initial energy lost by the end of the run, 1 - "
                 "E(t_end)/E(0), against the wall damping beta; dotted: no loss (below it "
                 "the total energy grew).")),
         grid_keys=("walls.beta",), max_dims=1),
    Kind("mixing", "two fluids of different rest density: mixing, centres of mass, "
         "lock-exchange fronts, Rayleigh-Taylor mixing zone, by density formulation",
         (Figure("mixing_index", "fig_mixing_index", ("analyses",),
                 "Entropy mixing index against time (cells of 4 spacings aligned with the "
                 "interface), one panel per density formulation and layout, one curve per "
                 "case."),
          Figure("mixing_com", "fig_mixing_com", ("analyses",),
                 "Centre-of-mass height of the heavy fluid minus that of the light fluid "
                 "against time, one panel per density formulation and layout, one curve "
                 "per case; falling: the heavy fluid sinks relative to the light."),
          Figure("mixing_fronts", "fig_mixing_fronts", ("analyses",),
                 "Lock exchange: front positions of the heavy current along the floor and "
                 "of the light current along the top, distance from the lock against time, "
                 "with the fitted constant-speed phase, per density formulation."),
          Figure("mixing_froude", "fig_mixing_froude", ("summary",),
                 "Lock exchange: Froude numbers U / sqrt(g' H) of the heavy and the light "
                 "current against the rest-density ratio, per density formulation; dotted: "
                 "Benjamin's energy-conserving 1/2 (Boussinesq limit). A panel without a "
                 "fitted front says so."),
          Figure("mixing_zone", "fig_mixing_zone", ("analyses",),
                 "Heavy over light (and the stable control): growth W(t) - W(0) of the "
                 "mixing-zone width against time, per density formulation, one curve per "
                 "case; dotted: 2 spacings, above which the zone counts as resolved."),
          Figure("mixing_interface", "fig_mixing_interface", ("runs",),
                 "Density field rho/rho0 near the interface in the first saved frames of a "
                 "case at the chosen ratio, heavy over light, one row per density "
                 "formulation."),
          Figure("mixing_snapshots", "fig_mixing_snapshots", ("runs",),
                 "Last frame of every run coloured by fluid (blue: fluid 0, bottom or left; "
                 "orange: fluid 1, top or right; the panel titles say which is heavy).")),
         grid_keys=("dam_break.layout", "fluids.1.rho0"), scenarios=("dam_break",),
         max_dims=3, min_fluids=2, report_needs=("analyses",),
         options={"interface_ratio": 4.0}),
    Kind("circle", "sloshing in a circular domain",
         (Figure("circle_snapshots", "fig_circle_snapshots", ("runs",),
                 "Sloshing inside a circular domain of radius R_max centred at (0, 0): "
                 "particles coloured by speed with the circular wall, and the hashing box "
                 "[-R_max, R_max]^2 dotted."),
          Figure("circle_energy", "fig_circle_energy", ("analyses",),
                 "Total energy and the largest distance from the centre against time.")),
         scenarios=("circle",)),
    Kind("showcase", "snapshots coloured by fluid, obstacles drawn",
         (Figure("showcase_snapshots", "fig_showcase_snapshots", ("runs",),
                 "Snapshots of every run coloured by fluid, with the obstacles drawn."),)),
    Kind("open", "sources and open boundaries: population and mass fluxes",
         (Figure("open_snapshots", "fig_open_snapshots", ("runs",),
                 "Snapshots coloured by speed of the runs with sources or open sides."),
          Figure("open_population", "fig_open_population", ("runs",),
                 "Number of particles, and the cumulative mass emitted and removed, "
                 "against time.")),
         scenarios=("jet", "tunnel")),
    Kind("generic", "any scenario, one or two swept parameters: a metric table and map",
         (Figure("metric", "fig_metric", ("summary",),
                 "The chosen metric of every run over the swept parameters (a line for one "
                 "parameter, a heat map for two); unstable runs are marked."),),
         max_dims=2, options={"metric": "energy_ratio_end"}),
)}

# every sweep may ask for snapshots of one of its runs (``snapshots: {point, times}``)
SNAPSHOTS = Figure("snapshots", "fig_snapshots", ("snapshot_run",),
                   "Snapshots of one run, particles coloured by speed, walls drawn.")

# scalar columns of a sweep table (sphlab.analysis.run_summary) a generic metric may be
METRICS = ("energy_ratio_end", "kinetic_end", "kinetic_end_over_max", "front_speed",
           "max_compression", "mixing_end", "t_end", "max_radius", "n_active_max",
           "mass_in_rate", "mass_out_rate")


def kind_of(spec: Mapping[str, Any]) -> Kind:
    return KINDS[spec.get("kind", "generic")]


def figures_of(spec: Mapping[str, Any]) -> list[Figure]:
    """The figures of one sweep: its kind's, plus snapshots if it asks for them."""
    out = list(kind_of(spec).figures)
    if spec.get("snapshots"):
        out.append(SNAPSHOTS)
    return out


def options_of(spec: Mapping[str, Any]) -> dict[str, Any]:
    """The kind's options with the sweep's own values over the defaults."""
    return {**kind_of(spec).options, **(spec.get("options") or {})}


# ------------------------------------------------------------------------ checking


class StudyError(ValueError):
    """A sweep of the study cannot run: names the sweep, the point, the key, the value
    and what was expected (``sweeps.<sweep>, point <point>: <key>: got <v>; expected <e>``).
    """

    def __init__(self, sweep: str, point: str | None, key: str, value: Any, expected: str):
        self.sweep, self.point, self.key = sweep, point, key
        self.value, self.expected = value, expected
        where = f"sweeps.{sweep}" + (f", point {point}" if point else "")
        super().__init__(f"{where}: {key}: got {value!r}; expected {expected}")


@dataclass(frozen=True)
class ResolvedPoint:
    """What the workflow needs to know of one run before it runs."""

    sweep: str
    point: str
    scenario: str
    n_estimate: int  # the plan's particle slots (initial particles, or capacity with sources)
    particle_steps: int  # n_estimate x the plan's number of steps: the run's work
    memory_bytes: float  # what the run is allowed for (sphlab.limits.memory_need)
    record_bytes: float  # its record, uncompressed (sphlab.limits.output_bytes)
    n_frames: int  # frames of its finished record
    results_sha256: str = ""  # its resolved config's identity (SimConfig.results_sha256)
    notes: tuple[str, ...] = ()  # its scenario's warnings (Scenario.notes)


def study_summary(resolved: Mapping[str, Mapping[str, ResolvedPoint]],
                  particle_steps_per_second: float, held: Callable[[ResolvedPoint], float],
                  free_bytes: float) -> list[str]:
    """What `snakemake -n` says of the study as a whole, before the first job: its runs,
    their work (particle-steps, and CPU time at ``particle_steps_per_second`` a thread),
    the size of their records (uncompressed, an upper bound) and the largest run; then a
    warning if what their records lack on disk (record size minus ``held``, the bytes of
    its record or partial record already there) may not fit the ``free_bytes`` where
    they go (the records are compressed, so they may still fit).
    The estimates are the plans' (:class:`ResolvedPoint`); the CPU time is at the
    rate the jobs' runtime requests assume, not a measurement."""
    runs = [r for points in resolved.values() for r in points.values()]
    if not runs:
        return []
    work = sum(r.particle_steps for r in runs)
    size = sum(r.record_bytes for r in runs)
    big = max(runs, key=lambda r: (r.record_bytes, r.particle_steps))
    lines = [f"sphlab: the study: {len(runs)} run{'s' * (len(runs) != 1)} in "
             f"{len(resolved)} sweep{'s' * (len(resolved) != 1)}, {work:.3g} particle-steps "
             f"({_cpu_time(work / particle_steps_per_second)} of one thread at the "
             f"{particle_steps_per_second:.3g} a second the jobs' runtimes assume, "
             "job_resources.particle_steps_per_second), "
             f"records of up to {_size(size)} (uncompressed); the largest: "
             f"sweeps.{big.sweep}, point {big.point} ({big.n_estimate:,} particle slots, "
             f"{big.n_frames:,} frames, up to {_size(big.record_bytes)})"]
    for sweep, points in resolved.items():  # each scenario warning once, with its points
        said: dict[str, list[str]] = {}
        for r in points.values():
            for note in r.notes:
                said.setdefault(note, []).append(r.point)
        for note, where in said.items():
            at = (f"every point ({len(where)})" if len(where) == len(points)
                  else "point" + "s" * (len(where) > 1) + " " + ", ".join(where))
            lines.append(f"sphlab: WARNING: sweeps.{sweep}, {at}: {note}")
    todo = sum(max(0.0, r.record_bytes - held(r)) for r in runs)
    if todo > free_bytes:
        lines.append(f"sphlab: WARNING: the records not yet on disk take up to {_size(todo)} "
                     f"uncompressed, and {_size(free_bytes)} are free where they go: "
                     "compressed they may fit (they took 29-95 % of that size in the "
                     "test suite's studies), or the study stops on a full disk")
    return lines


def _cpu_time(seconds: float) -> str:
    if seconds < 0.5:
        return "under 1 s"
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} minutes"
    if seconds < 172800:
        return f"{seconds / 3600:.1f} hours"
    return f"{seconds / 86400:,.1f} days"


def _size(nbytes: float) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9)):
        if nbytes >= 0.1 * scale:
            return f"{nbytes / scale:.3g} {unit}"
    return f"{nbytes / 1e6:.3g} MB"


def priority_of(point: ResolvedPoint) -> float:
    """The Snakemake priority of a run: log10 of its particle-steps (2 decimals), so the
    runs with the most work start first (longest first) and the small ones fill in."""
    return round(math.log10(max(point.particle_steps, 1)), 2)


def run_threads(n: int, particles_per_thread: int, max_threads: int | None = None) -> int:
    """Threads of a run of ``n`` particles: ceil(n / particles_per_thread), at least 1,
    at most ``max_threads`` (Snakemake caps it by --cores as well)."""
    t = max(1, math.ceil(n / particles_per_thread))
    return min(t, max_threads) if max_threads else t


# What a simulation job asks a scheduler for (Snakemake's mem_mb and runtime; SLURM's
# --mem and --time): at least MIN_JOB_MB, and START_MINUTES for start-up and the record
# on top of the run's particle-steps at the study's rate.
MIN_JOB_MB = 1000
START_MINUTES = 5
# the serial share of a run for its threads' speed-up (Amdahl: 1 / (s + (1 - s) / t)):
# 1/3 gives 1.5x at 2 threads (measured 1.25-1.8x, docs/performance.md) and never more
# than 3x, as nothing above two threads was measured
SERIAL_SHARE = 1 / 3


def run_memory_mb(point: ResolvedPoint) -> int:
    """mem_mb of the run's job: the memory the run is allowed for (the estimate its own
    memory limit checks, 1.5-2.2x the peak measured), in MB rounded up to a hundred,
    at least MIN_JOB_MB."""
    return _job_mb(point.memory_bytes, MIN_JOB_MB)


def _job_mb(need_bytes: float, floor_mb: int) -> int:
    """``need_bytes`` in MB, rounded up to a hundred, at least ``floor_mb``."""
    return max(floor_mb, math.ceil(need_bytes / 1e8) * 100)


def run_minutes(point: ResolvedPoint, threads: int, particle_steps_per_second: float,
                max_minutes: int | None = None) -> int:
    """runtime (minutes) of the run's job: START_MINUTES plus its particle-steps at
    ``particle_steps_per_second`` for one thread, sped up by Amdahl's law with
    SERIAL_SHARE for ``threads``, rounded up; at most ``max_minutes`` (a partition's
    limit: the run then goes on from its checkpoint in the job's next attempt, so it
    needs :func:`run_attempts` attempts)."""
    return min(_run_minutes(point, threads, particle_steps_per_second),
               int(max_minutes) if max_minutes else math.inf)


def _run_minutes(point: ResolvedPoint, threads: int, particle_steps_per_second: float) -> int:
    t = max(threads, 1)
    speedup = 1 / (SERIAL_SHARE + (1 - SERIAL_SHARE) / t)
    return START_MINUTES + math.ceil(point.particle_steps / (particle_steps_per_second
                                                             * speedup) / 60)


def run_attempts(point: ResolvedPoint, threads: int, particle_steps_per_second: float,
                 max_minutes: int | None = None) -> int:
    """Attempts the run's job needs when each may take at most ``max_minutes``: every
    attempt after the first resumes from the checkpoint and pays START_MINUTES again."""
    minutes = _run_minutes(point, threads, particle_steps_per_second)
    if not max_minutes or minutes <= max_minutes:
        return 1
    per_attempt = max(int(max_minutes) - START_MINUTES, 1)
    return math.ceil((minutes - START_MINUTES) / per_attempt)


# The jobs that load whole run records (a sweep's analysis, a run's movie) hold about
# READER_FACTOR x the record in memory at their peak, on top of READER_BASE: measured
# with a record of 1.39 GB (N = 31,752, 1,069 frames), the analysis peaked at 2.96 GB
# and the movie at 2.39 GB (docs/performance.md). Their time: READER_START minutes plus
# the records at READER_BYTES_PER_SECOND (the analysis read 50 MB/s there) and
# READER_FRAME_SECONDS a frame (the analysis spends 1.4-3 ms a frame at N = 2k-8k).
READER_BASE = 300e6
READER_FACTOR = 2.5
READER_START = 5
READER_BYTES_PER_SECOND = 5e6
READER_FRAME_SECONDS = 0.01


def reader_memory_mb(record_bytes: float, floor_mb: int, attempt: int = 1) -> int:
    """mem_mb of a job that loads records of up to ``record_bytes`` one at a time: READER_BASE
    + READER_FACTOR x the record, in MB rounded up to a hundred, at least ``floor_mb``;
    ``attempt`` times that in the job's attempt number ``attempt`` (a reader killed for
    its memory is retried with more)."""
    return _job_mb(READER_BASE + READER_FACTOR * record_bytes, floor_mb) * _attempt(attempt)


def _attempt(attempt: int) -> int:
    if isinstance(attempt, bool) or not isinstance(attempt, int) or attempt < 1:
        raise ValueError(f"attempt: got {attempt!r}; expected an integer >= 1")
    return attempt


def reader_minutes(total_bytes: float, floor_minutes: int, frames: int = 0) -> int:
    """runtime (minutes) of a job that loads ``total_bytes`` of records holding ``frames``
    frames in all: READER_START plus the bytes at READER_BYTES_PER_SECOND and
    READER_FRAME_SECONDS a frame, rounded up, at least ``floor_minutes``."""
    seconds = total_bytes / READER_BYTES_PER_SECOND + READER_FRAME_SECONDS * frames
    return max(floor_minutes, READER_START + math.ceil(seconds / 60))


# A movie also keeps its frames (a 640 x 480 RGB image, 0.92 MB, for the MP4, a half-size
# copy for the GIF and the GIF's stacked array) and draws each: about 0.15 s a frame at
# N = 2k-8k; the 120 frames of N = 31,752 took 63 s with the record's load.
MOVIE_FRAME_BYTES = 2e6
MOVIE_FRAME_SECONDS = 0.5
MOVIE_PARTICLE_FRAME_SECONDS = 1e-5


def movie_need_bytes(record_bytes: float, frames: int) -> float:
    """Bytes a movie of ``frames`` frames of a record of ``record_bytes`` (uncompressed)
    needs: the record loaded as by any reader of whole records, and MOVIE_FRAME_BYTES a
    frame (the workflow's movie jobs and ``sphlab movie`` alike)."""
    return READER_BASE + READER_FACTOR * record_bytes + MOVIE_FRAME_BYTES * frames


def movie_memory_mb(point: ResolvedPoint, max_frames: int, floor_mb: int,
                    attempt: int = 1) -> int:
    """mem_mb of the run's movie of at most ``max_frames`` frames (:func:`movie_need_bytes`;
    ``attempt`` times in attempt ``attempt``, as :func:`reader_memory_mb`)."""
    need = movie_need_bytes(point.record_bytes, min(max_frames, point.n_frames))
    return _job_mb(need, floor_mb) * _attempt(attempt)


def movie_minutes(point: ResolvedPoint, max_frames: int, floor_minutes: int) -> int:
    """runtime (minutes) of the run's movie: its record's load (:func:`reader_minutes`)
    and, per frame, MOVIE_FRAME_SECONDS + MOVIE_PARTICLE_FRAME_SECONDS a particle."""
    frames = min(max_frames, point.n_frames)
    draw = frames * (MOVIE_FRAME_SECONDS + MOVIE_PARTICLE_FRAME_SECONDS * point.n_estimate)
    return max(floor_minutes, reader_minutes(point.record_bytes, 0) + math.ceil(draw / 60))


def resolve_point(sweep: str, spec: Mapping[str, Any], point: str):
    """The SimConfig of one point, or a StudyError naming sweep, point and key."""
    from sphlab.load import load_config
    from sphlab.spec import ConfigError

    try:
        return load_config(spec["config"], run_overrides(spec, point))
    except ConfigError as err:
        key = err.path
        grid = {g["key"]: n for n, g in spec["grid"].items()}
        source = (f" (grid parameter {grid[key]!r})" if key in grid
                  else " (set)" if key in (spec.get("set") or {}) else "")
        raise StudyError(sweep, point, key + source, err.value, err.expected) from None
    except OSError as err:
        import os

        where = ("" if os.path.isabs(str(spec["config"]))
                 else f"; a relative path is from the working directory {os.getcwd()}")
        raise StudyError(sweep, None, "config", spec["config"],
                         f"a readable scenario config ({err.strerror}{where})") from None


def check_grid(sweep: str, grid: Mapping[str, Mapping[str, Any]]) -> None:
    """Each grid parameter sweeps its own config key, over values that make distinct
    parts of a run's path (``name~value``, as Paramspace writes them): a repeated value
    (also ``100`` and ``100.0``, both ``name~100.0`` in a column of floats) would be one
    run twice, and ``/`` or ``~`` in a value would split its path."""
    owner: dict[str, str] = {}
    for name, entry in grid.items():
        key = entry["key"]
        if key in owner:
            raise StudyError(sweep, None, f"grid.{name}.key", key,
                             f"a key no other grid parameter sweeps (grid.{owner[key]} "
                             "sweeps it)")
        owner[key] = name
        values = list(entry["values"])
        parts = points({"grid": {name: entry}})  # the column alone renders as in the grid
        seen: dict[str, Any] = {}
        for value, part in zip(values, parts, strict=True):
            if isinstance(value, str) and not value.strip():
                raise StudyError(sweep, None, f"grid.{name}.values", value,
                                 "values that are not empty (an empty value would be the "
                                 f"run's path part '{name}{SEP}' and read as null)")
            if isinstance(value, float) and not math.isfinite(value):
                raise StudyError(sweep, None, f"grid.{name}.values", value,
                                 "finite numbers (a NaN or infinite value cannot be a run's "
                                 "parameter; its path would read 'NA' or 'inf')")
            text = part.split(SEP, 1)[1]
            if "/" in text or SEP in text:
                raise StudyError(sweep, None, f"grid.{name}.values", value,
                                 f"values without '/' or '{SEP}' (they separate the parts "
                                 "of a run's path)")
            if "\\" in text:
                raise StudyError(sweep, None, f"grid.{name}.values", value,
                                 "values without '\\' (the netCDF library refuses a "
                                 "record whose path holds one)")
            if text in seen:
                raise StudyError(sweep, None, f"grid.{name}.values", values,
                                 f"distinct values ({seen[text]!r} and {value!r} are both "
                                 f"the point {part})")
            seen[text] = value


def check_sweep(sweep: str, spec: Mapping[str, Any],
                run_limits: Mapping[str, Any] | None = None) -> dict[str, ResolvedPoint]:
    """Resolve every point of one sweep and check what its kind needs."""
    name = spec.get("kind", "generic")
    if name not in KINDS:
        raise StudyError(sweep, None, "kind", name, f"one of {sorted(KINDS)}")
    kind = KINDS[name]
    grid = spec["grid"]
    check_grid(sweep, grid)
    keys = [g["key"] for g in grid.values()]
    both = [k for k in (spec.get("set") or {}) if k in keys]
    if both:
        name_of = next(n for n, g in grid.items() if g["key"] == both[0])
        raise StudyError(sweep, None, f"set.{both[0]}", spec["set"][both[0]],
                         f"a key the grid does not sweep (grid.{name_of} sweeps it, and its "
                         "values would replace this one in every run): remove one of them")
    for key in kind.grid_keys:
        if key not in keys:
            raise StudyError(sweep, None, "grid", keys,
                             f"a grid over {' and '.join(kind.grid_keys)} (kind {name})")
    if kind.max_dims is not None and len(grid) > kind.max_dims:
        raise StudyError(sweep, None, "grid", list(grid),
                         f"at most {kind.max_dims} swept parameter(s) (kind {name})")
    _check_kind_grid(sweep, name, grid)
    given = spec.get("options") or {}
    unknown = sorted(set(given) - set(kind.options))
    if unknown:
        from sphlab.spec import unknown_key_hint

        hint = unknown_key_hint(unknown[0], given[unknown[0]], kind.options) if kind.options else ""
        raise StudyError(sweep, None, "options", unknown,
                         f"options of kind {name}: {sorted(kind.options) or 'none'}{hint}")
    opts = options_of(spec)
    if "metric" in opts and opts["metric"] not in METRICS:
        raise StudyError(sweep, None, "options.metric", opts["metric"],
                         f"one of {list(METRICS)}")
    pts = points(spec)
    from sphlab.scenarios import get_scenario

    out, cfgs, first_of = {}, {}, {}
    for p in pts:  # each point's values checked before the points are named elsewhere
        cfg = cfgs[p] = resolve_point(sweep, spec, p)
        digest = json.dumps(cfg.to_dict(), sort_keys=True)  # every key, checkpoint_every too
        if digest in first_of:
            raise StudyError(sweep, None, "grid", [first_of[digest], p],
                             "points that make different runs (these two resolve to the "
                             "same config: a value given twice, e.g. as '1e2' and 100)")
        first_of[digest] = p
        if kind.scenarios is not None and cfg.scenario not in kind.scenarios:
            raise StudyError(sweep, p, "scenario", cfg.scenario,
                             f"one of {list(kind.scenarios)} (kind {name})")
        if len(cfg.fluids) < kind.min_fluids:
            raise StudyError(sweep, p, "fluids", [f.name for f in cfg.fluids],
                             f"at least {kind.min_fluids} fluids (kind {name})")
        _check_kind_point(sweep, p, name, cfg)
        size = plan_size(sweep, p, cfg, run_limits)
        out[p] = ResolvedPoint(sweep, p, cfg.scenario, size.n_capacity,
                               size.n_capacity * size.n_steps, size.memory_bytes,
                               size.record_bytes, size.n_frames, cfg.results_sha256(),
                               tuple(get_scenario(cfg.scenario).notes(cfg)))
    movie = spec.get("movie", [])
    for p in [] if movie == "all" else movie:
        if p not in pts:
            raise StudyError(sweep, None, "movie", p,
                             f"a point of the sweep: {pts}{_did_you_mean(p, pts)}")
    snap = spec.get("snapshots")
    if snap and snap["point"] not in pts:
        raise StudyError(sweep, None, "snapshots.point", snap["point"],
                         f"a point of the sweep: {pts}{_did_you_mean(snap['point'], pts)}")
    _check_options(sweep, spec, cfgs)
    if snap:
        t_end = cfgs[snap["point"]].time.t_end
        late = [t for t in snap["times"] if t > t_end]
        if late:
            raise StudyError(sweep, snap["point"], "snapshots.times", snap["times"],
                             f"times within the run, 0 to its t_end = {t_end:g} s "
                             f"({late} come after it)")
    return out


#: the keys a validation sweep may sweep: its runs differ in resolution only
VALIDATION_KEYS = ("particles.n_particles", "particles.spacing")


def _check_kind_grid(sweep: str, name: str, grid: Mapping[str, Mapping[str, Any]]) -> None:
    """A validation sweep is a resolution study: one swept key, N or the spacing (its
    report and figures label the runs by N and compare each with the same experiment)."""
    keys = [g["key"] for g in grid.values()]
    if name == "validation" and (len(keys) != 1 or keys[0] not in VALIDATION_KEYS):
        raise StudyError(sweep, None, "grid", keys,
                         f"one swept key, {' or '.join(VALIDATION_KEYS)} (kind validation "
                         "compares runs of different resolution with one experiment; "
                         "sweep other keys with kind generic)")


def _check_kind_point(sweep: str, point: str, name: str, cfg) -> None:
    """What one resolved run must be for its kind's figures and report to be true of it:
    a stability run has a fixed dt (the map draws the limits c dt / h = 1 and 10 mu dt /
    (rho0 h^2) = 1 at one dt; the default dt follows each run's kappa and would keep every
    run inside them); a validation run is Martin & Moyce's column, height 2 x width
    (n^2 = 2, the geometry of Tables 2 and 6), of one fluid."""
    if name == "stability" and cfg.time.dt is None:
        raise StudyError(sweep, point, "time.dt", None,
                         "a fixed time step (kind stability maps stability at one dt; the "
                         "default dt follows each run's kappa, so no run would cross the "
                         "limits drawn): set time.dt in the sweep's set")
    if name == "validation":
        a, height = cfg.params.width, cfg.params.height
        if not math.isclose(height, 2.0 * a, rel_tol=1e-9):
            raise StudyError(sweep, point, "dam_break.height", height,
                             f"2 x dam_break.width = {2.0 * a:g} m (Martin & Moyce's column "
                             "of height n^2 a with n^2 = 2, the geometry of the tables it "
                             "is compared with)")
        if cfg.params.layout != "single":
            raise StudyError(sweep, point, "dam_break.layout", cfg.params.layout,
                             "'single' (one fluid, as in the experiment)")


def _finite_number(value) -> bool:
    """A table's cell that is a finite number (numpy's too, or text of one: a column
    that holds one other cell reads as text; not a bool)."""
    if isinstance(value, bool):
        return False
    try:
        return math.isfinite(float(value))
    except (TypeError, ValueError):
        return False


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _check_options(sweep: str, spec: Mapping[str, Any], cfgs: Mapping[str, Any]) -> None:
    """The kind's options name what the sweep ran: a stability slice is one of the grid's
    values (or null, the middle one); a mixing sweep's interface_ratio, when given, one
    of its rest-density ratios fluids.1.rho0 / fluids.0.rho0 (the figures and the report
    show that case; without it the one nearest 4 is shown)."""
    given = spec.get("options") or {}
    grid = spec["grid"]
    for option, key in (("kappa_slice_mu", "physics.mu"), ("mu_slice_kappa", "physics.kappa")):
        if given.get(option) is None:
            continue
        values = next(sorted(float(v) for v in g["values"]) for g in grid.values()
                      if g["key"] == key)
        value = given[option]
        if not _number(value) or not any(math.isclose(value, v, rel_tol=1e-12) for v in values):
            raise StudyError(sweep, None, f"options.{option}", value,
                             f"one of the grid's {key} values {values} (or null: the "
                             "middle one)")
    if "interface_ratio" in given:
        value = given["interface_ratio"]
        ratios = sorted({cfg.fluids[1].rho0 / cfg.fluids[0].rho0 for cfg in cfgs.values()})
        if not _number(value) or not any(math.isclose(value, r, rel_tol=1e-9) for r in ratios):
            shown = [float(f"{r:.6g}") for r in ratios]
            raise StudyError(sweep, None, "options.interface_ratio", value,
                             f"one of the sweep's rest-density ratios fluids.1.rho0 / "
                             f"fluids.0.rho0: {shown}")


def check_run_limits(run_limits: Mapping[str, Any] | None) -> None:
    """Refuse a ``run_limits`` value that is not finite (YAML's .inf passes the schema's
    number > 0, and sphlab run refuses it in every job)."""
    for name, value in (run_limits or {}).items():
        if isinstance(value, float) and not math.isfinite(value):
            raise StudyFileError(f"run_limits.{name}: got {value!r}; expected a finite "
                                 "number > 0, or null for sphlab run's default")


def study_limits(run_limits: Mapping[str, Any] | None = None):
    """The :class:`sphlab.limits.Limits` the DAG checks a study's runs against: the
    study's ``run_limits`` (sphlab run's defaults where null; no memory limit when it
    is null, the run checks its node's), no disk check (the run checks it where it runs),
    and refusals that say which ``run_limits`` key raises a limit."""
    from sphlab.limits import STUDY_KEYS, Limits

    given = {k: v for k, v in (run_limits or {}).items() if v is not None}
    defaults = Limits(max_memory=math.inf)
    return Limits(max_steps=int(given.get("max_steps", defaults.max_steps)),
                  max_memory=float(given["max_memory_gb"]) * 1e9 if "max_memory_gb" in given
                  else math.inf,
                  max_output=float(given["max_output_gb"]) * 1e9 if "max_output_gb" in given
                  else defaults.max_output,
                  check_disk=False, raise_with=tuple(STUDY_KEYS.items()))


def run_limit_flags(run_limits: Mapping[str, Any] | None = None) -> str:
    """The `sphlab run` flags of a study's ``run_limits`` ('' when all are null)."""
    from sphlab.limits import RUN_FLAGS

    def shown(name: str, value) -> str:  # exactly the value the DAG checked
        return str(int(value)) if name == "max_steps" else repr(float(value))

    return " ".join(f"{RUN_FLAGS[k]} {shown(k, v)}"
                    for k, v in (run_limits or {}).items() if v is not None)


def plan_size(sweep: str, point: str, cfg, run_limits: Mapping[str, Any] | None = None):
    """Steps, particle slots and bins of the run (:func:`sphlab.plan.run_size`: the plan's
    own resolution and checks of the derived quantities, h, bins, dt, steps, output size,
    up to the mass rule, with no kernel loaded); a StudyError names the sweep, the point
    and the key when one is out of range. The memory limit and free disk space are left
    to the run itself, on the machine it runs on (a cluster node, not the login node that
    builds the DAG)."""
    from sphlab.plan import run_size
    from sphlab.spec import ConfigError

    try:
        return run_size(cfg, study_limits(run_limits))
    except ConfigError as err:
        raise StudyError(sweep, point, err.path, err.value, err.expected) from None


#: the experiment's tables (config key experiment.<name>): the columns a validation uses
EXPERIMENT_COLUMNS = {"surge": ("T", "Z"), "height": ("tau", "H")}


def check_experiment(experiment: Mapping[str, Any]) -> None:
    """The experiment's tables read as a validation reads them (sphlab.io.read_experiment):
    StudyFileError naming the key, the file and what was expected when one is not a
    regular file, does not parse as CSV, lacks a column, or holds fewer than 2 rows or a
    value that is not a finite number (found at snakemake -n, not in the validation job
    after the simulations)."""
    import os

    from sphlab.io import read_experiment

    for name, columns in EXPERIMENT_COLUMNS.items():
        path = str(experiment[name])
        want = (f"a CSV table (# comment lines) with the numeric columns "
                f"{' and '.join(columns)}")

        def refuse(why: str) -> None:
            raise StudyFileError(f"experiment.{name}: got {path!r} ({why}); expected {want}")

        if not os.path.isfile(path):
            refuse("not a regular file" if os.path.exists(path) else "no such file")
        try:
            table = read_experiment(path)
        except (ValueError, OSError, UnicodeDecodeError) as exc:  # pandas' ParserError is one
            refuse(f"it does not read as CSV: {str(exc).strip().splitlines()[-1]}")
        missing = [c for c in columns if c not in table.columns]
        if missing:
            refuse(f"no column {' or '.join(missing)}; its columns are {list(table.columns)}")
        if len(table) < 2:
            refuse(f"{len(table)} row{'s' * (len(table) != 1)}")
        for c in columns:
            bad = [v for v in table[c] if not _finite_number(v)]
            if bad:
                refuse(f"column {c} holds {bad[0]!r}, not a finite number")


MAX_RUNS = 10_000  # the config's max_runs by default


def count_runs(spec: Mapping[str, Any]) -> int:
    """The number of runs of a sweep: the product of its grid's value counts (0 for a grid
    that is not a mapping of value lists; check_grid names what is wrong with it)."""
    grid = spec.get("grid") if isinstance(spec, Mapping) else None
    if not isinstance(grid, Mapping):
        return 0
    counts = [len(g["values"]) if isinstance(g, Mapping) and isinstance(g.get("values"), list)
              else 0 for g in grid.values()]
    return math.prod(counts) if counts else 0


def check_study(sweeps: Mapping[str, Mapping[str, Any]],
                run_limits: Mapping[str, Any] | None = None, max_runs: int = MAX_RUNS
                ) -> dict[str, dict[str, ResolvedPoint]]:
    """Check every sweep (in order) against the study's ``run_limits``; the first bad
    point raises a StudyError. The runs are counted first: more than ``max_runs`` in
    all is refused before any point is resolved."""
    if not sweeps:
        raise StudyError("(none)", None, "sweeps", dict(sweeps or {}), "at least one sweep")
    counts = {name: count_runs(spec) for name, spec in sweeps.items()}
    if sum(counts.values()) > max_runs:
        big = max(counts, key=counts.get)
        grid = sweeps[big]["grid"]
        shape = " x ".join(str(len(g["values"])) for g in grid.values())
        raise StudyError(big, None, "grid", f"{counts[big]:,} runs ({shape})",
                         f"at most max_runs = {max_runs:,} runs in the study, which has "
                         f"{sum(counts.values()):,} (raise max_runs in the config to run "
                         "more; each run is checked at snakemake -n, about 5 ms a run)")
    return {name: check_sweep(name, spec, run_limits) for name, spec in sweeps.items()}


def ordered_sweeps(sweeps: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """Sweep names in report order: by kind (the order of KINDS), then as in the config."""
    order = {k: i for i, k in enumerate(KINDS)}
    return sorted(sweeps, key=lambda s: order[sweeps[s].get("kind", "generic")])


# ------------------------------------------------------------------------ data for figures


@dataclass
class SweepData:
    """What a figure or report section of one sweep reads, loaded from the workflow's
    files by :func:`load_sweep_data`; only the inputs a figure needs are filled."""

    name: str
    spec: Mapping[str, Any]
    points: list[str]
    labels: list[str]
    options: dict[str, Any]
    settings: dict[str, Any] = field(default_factory=dict)
    sweep: Any = None        # xarray Dataset of sweep.nc
    summary: Any = None      # pandas DataFrame of summary.csv
    analyses: list = field(default_factory=list)
    runs: list = field(default_factory=list)
    validation: Any = None   # DataFrame of validation_points.csv
    experiment: dict = field(default_factory=dict)
    snapshot_run: Any = None


def load_sweep_data(name: str, spec: Mapping[str, Any], inputs: Mapping[str, Any],
                    settings: Mapping[str, Any] | None = None) -> SweepData:
    """Load the files named in ``inputs`` (keys as in :attr:`Figure.needs`). Tables and
    analyses are read whole; run records are opened lazily, so a figure reads only the
    frames it draws (each frame is one netCDF chunk)."""
    import pandas as pd
    import xarray as xr

    from sphlab.io import open_run

    pts = points(spec)
    data = SweepData(name, spec, pts, [point_label(p, spec["grid"]) for p in pts],
                     options_of(spec), dict(settings or {}))

    def _nc(path):
        with xr.open_dataset(path, decode_times=False) as ds:
            return ds.load()

    if "sweep" in inputs:
        data.sweep = _nc(inputs["sweep"])
    if "summary" in inputs:
        data.summary = pd.read_csv(inputs["summary"])
    if "analyses" in inputs:
        data.analyses = [_nc(p) for p in inputs["analyses"]]
    if "runs" in inputs:
        data.runs = [open_run(p) for p in inputs["runs"]]
    if "validation" in inputs:
        data.validation = pd.read_csv(inputs["validation"])
    if "surge" in inputs:
        from sphlab.io import read_experiment

        data.experiment = {"surge": read_experiment(inputs["surge"]),
                           "height": read_experiment(inputs["height"])}
    if "snapshot_run" in inputs:
        data.snapshot_run = open_run(inputs["snapshot_run"])
    return data
