import os
import shlex
import sys

from snakemake.exceptions import WorkflowError

from sphlab.study import (
    StudyError,
    StudyFileError,
    check_experiment,
    check_study,
    count_runs,
    figures_of,
    kind_of,
    movie_memory_mb,
    movie_minutes,
    points as sweep_points,
    priority_of,
    reader_memory_mb,
    reader_minutes,
    run_attempts,
    run_memory_mb,
    run_minutes,
    run_limit_flags,
    run_overrides,
    run_threads,
    study_summary,
    with_key_units,
    with_numbers_read,
)
from sphlab.startup import lean_cache_loads

RESULTS = config["results"]
WARM_OUTPUT = f"{RESULTS}/.numba_cache_warm.nc"  # every simulation's (ancient) input
# The simulations' checkpoint interval reaches their command through the environment,
# not a param: it cannot change a record, and a param's new value would rerun every
# simulation. Every job (a cluster job too) parses this file, so its shell has it.
os.environ.update(SPHLAB_CHECKPOINT_EVERY=str(config["checkpoint_every"]))
# The study's run limits reach the simulations the same way (a limit only refuses a run,
# it cannot change a record): sphlab run's --max-* flags, or nothing.
os.environ.update(SPHLAB_RUN_LIMITS=run_limit_flags(config["run_limits"]))


def _complete_warm_output(path=WARM_OUTPUT, state=".snakemake"):
    """Clear the incomplete mark of a warm-up output that is complete.

    A controller stopped while warm_numba_cache runs leaves the job's output marked
    incomplete, and the job itself (a process or a batch job of its own) often finishes
    it later. With --rerun-incomplete, Snakemake 9 then forces that job and, because
    the simulations' input is ancient(), schedules nothing downstream of it: the next
    invocation ran only the warm-up (snakemake/snakemake#4166). `sphlab run -o` writes
    the output under a temporary name and renames it when done, so an output that
    exists is complete; its mark is removed here (in every invocation, `-n` too), as
    `snakemake --cleanup-metadata` would, unless a controller's lock names the output
    (one that is making it now). It reads Snakemake's default file store of metadata
    (.snakemake/incomplete, .snakemake/locks); with another store, or anything it cannot
    read, it does nothing and the invocation goes on as Snakemake alone would."""
    import stat
    from base64 import urlsafe_b64encode
    from pathlib import Path

    key = urlsafe_b64encode(path.encode()).decode()
    mark, locks = Path(state, "incomplete", key), Path(state, "locks")
    try:
        if len(key) >= 255 or not stat.S_ISREG(os.stat(path).st_mode):
            return
        with open(path, "rb") as f:
            if f.read(4) not in (b"\x89HDF", b"CDF\x01", b"CDF\x02"):  # netCDF-4, 3
                return
        if not mark.is_file():
            return
        for lock in locks.iterdir() if locks.exists() else ():
            if path in lock.read_text().splitlines():  # a controller that makes it now
                return
        mark.unlink(missing_ok=True)
    except OSError:
        return
    print(
        f"sphlab: {path} is complete (written whole by sphlab run) but was marked "
        "incomplete by a controller stopped while it was made; mark removed, so the "
        "simulations are scheduled (snakemake/snakemake#4166)",
        file=sys.stderr,
    )


if workflow.is_main_process:
    _complete_warm_output()


def _pdf_engine_problem():
    """None when the report's PDF can be made here, else why not (said once, at DAG time)."""
    from sphlab.pdf import PdfEngineUnavailable, check_engines

    try:
        check_engines()
    except PdfEngineUnavailable as exc:
        print(f"sphlab: the report's PDF is skipped: {exc}", file=sys.stderr)
        return str(exc)
    return None


PDF_ENGINE = _pdf_engine_problem()
# a grid value given as the text of a number ("3000", 1e3) is that number: one spelling
# of a value in its run's path, sweep.nc and the tables
SWEEPS = with_numbers_read(config["sweeps"])

# Every point of every sweep resolved with sphlab's config loader before the DAG is built:
# a bad key, type or range fails `snakemake -n` here, naming sweep, point, key and value.
# The plans call one cached kernel: loaded as `sphlab run` loads its kernels, without
# numba's full target refresh (sphlab.startup).
lean_cache_loads()
if any(
    isinstance(spec, dict) and spec.get("kind") == "validation"
    for spec in SWEEPS.values()
):
    try:  # the tables a validation job reads, read now, before any simulation runs
        check_experiment(config["experiment"])
    except StudyFileError as err:
        raise WorkflowError(f"bad study: {err}") from None
_N_RUNS = sum(count_runs(spec) for spec in SWEEPS.values())
# a long check is said, once (more than max_runs is refused at once, before any is checked)
if workflow.is_main_process and 500 < _N_RUNS <= config["max_runs"]:
    print(
        f"sphlab: checking the {_N_RUNS:,} runs of the study (about 5 ms each)...",
        file=sys.stderr,
        flush=True,
    )
try:
    RESOLVED = check_study(SWEEPS, config["run_limits"], config["max_runs"])
except StudyError as err:
    raise WorkflowError(f"bad study: {err}") from None
SWEEPS = with_key_units(SWEEPS)  # a grid entry without a unit gets its config key's

POINTS = {name: sweep_points(spec) for name, spec in SWEEPS.items()}


def _say_study_size():
    """Say at DAG time how large the study is (runs, work, records) and warn when the
    records still to write may not fit the free space where they go."""
    import shutil
    from pathlib import Path

    where = Path(RESULTS, "runs")
    probe = where
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    try:
        free = shutil.disk_usage(probe).free
    except OSError:
        free = float("inf")

    def held(run):
        """Bytes of the run's record, or of the partial record a resume continues."""
        for name, whole in (
            (f"{run.point}.nc", True),
            (f"{run.point}.nc.partial", False),
        ):
            try:
                size = (where / run.sweep / name).stat().st_size
            except OSError:
                continue
            return run.record_bytes if whole else float(size)
        return 0.0

    lines = study_summary(
        RESOLVED, config["job_resources"]["particle_steps_per_second"], held, free
    )
    for line in lines:
        print(line, file=sys.stderr)


if workflow.is_main_process:  # not in each job's own parse (a cluster node's)
    _say_study_size()


def _say_attempts():
    """Say at DAG time which runs job_resources.max_runtime splits over several attempts
    (each resuming from the checkpoint): --retries must allow them, or the run stops
    unfinished (the SLURM profile sets retries: 2)."""
    res = config["job_resources"]
    cap = res.get("max_runtime")
    if not cap:
        return
    for sweep, resolved in RESOLVED.items():
        for point, run in resolved.items():
            threads = _job_threads(_threads_of(run))
            need = run_attempts(run, threads, res["particle_steps_per_second"], cap)
            if need > 1:
                print(
                    f"sphlab: sweeps.{sweep}, point {point}: needs {need} attempts of at "
                    f"most {cap} minutes (job_resources.max_runtime): run with --retries "
                    f"{need - 1} or more, or it stops unfinished",
                    file=sys.stderr,
                )


def _job_threads(threads):
    """The threads Snakemake gives a job that asks for ``threads``: capped by
    --max-threads and by --cores (a dry run without --cores takes 1), as it caps them, so
    that the attempts said here are those of the jobs' runtimes."""
    cores = workflow.global_resources.get("_cores")
    for cap in (workflow.resource_settings.max_threads, getattr(cores, "value", cores)):
        if isinstance(cap, int):
            threads = min(threads, cap)
    return threads


def _threads_of(run):
    """ceil(N / threads.particles_per_thread) numba threads for a resolved run (at most
    threads.max)."""
    thr = config["threads"]
    return run_threads(run.n_estimate, thr["particles_per_thread"], thr.get("max"))


_say_attempts()


wildcard_constraints:
    sweep="|".join(SWEEPS),
    point="[a-z][a-z0-9_]*~[^/]+(/[a-z][a-z0-9_]*~[^/]+)*",


def points(sweep):
    """The Paramspace paths of a sweep, e.g. kappa~100.0/mu~0.1."""
    return POINTS[sweep]


def set_arguments(wildcards):
    """`--set key=value` arguments of one run: the sweep's fixed set, then its grid point."""
    sets = run_overrides(SWEEPS[wildcards.sweep], wildcards.point)
    return " ".join(f"--set {shlex.quote(s)}" for s in sets)


def simulate_threads(wildcards):
    """ceil(N / threads.particles_per_thread) numba threads, N from the resolved config;
    Snakemake caps it by --cores (and threads.max caps it on a cluster)."""
    return _threads_of(RESOLVED[wildcards.sweep][wildcards.point])


def simulate_mem_mb(wildcards):
    """mem_mb of a simulation job: the memory its run is allowed for (study.run_memory_mb)."""
    return run_memory_mb(RESOLVED[wildcards.sweep][wildcards.point])


def simulate_runtime(wildcards, threads):
    """runtime (minutes) of a simulation job from its particle-steps (study.run_minutes)."""
    res = config["job_resources"]
    return run_minutes(
        RESOLVED[wildcards.sweep][wildcards.point],
        threads,
        res["particle_steps_per_second"],
        res.get("max_runtime"),
    )


def analyse_resources(sweep):
    """mem_mb and runtime of a sweep's analysis, which loads its records one by one: the
    largest decides the memory (more in each retry), all of them the time
    (study.reader_memory_mb, _minutes)."""
    runs = RESOLVED[sweep].values()
    largest = max(run.record_bytes for run in runs)
    return {
        "mem_mb": lambda wildcards, attempt: reader_memory_mb(largest, 2000, attempt),
        "runtime": reader_minutes(
            sum(run.record_bytes for run in runs), 20, sum(run.n_frames for run in runs)
        ),
    }


def movie_mem_mb(wildcards, attempt):
    """mem_mb of a run's movie: its record and its frames, more in each retry
    (study.movie_memory_mb)."""
    run = RESOLVED[wildcards.sweep][wildcards.point]
    return movie_memory_mb(run, config["movies"]["max_frames"], 3000, attempt)


def movie_runtime(wildcards):
    """runtime (minutes) of a run's movie (study.movie_minutes)."""
    run = RESOLVED[wildcards.sweep][wildcards.point]
    return movie_minutes(run, config["movies"]["max_frames"], 15)


def simulate_priority(wildcards):
    """Longest runs first: log10 of the run's particle-steps (from its plan)."""
    return priority_of(RESOLVED[wildcards.sweep][wildcards.point])


def run_files(sweep):
    return expand(f"{RESULTS}/runs/{sweep}/{{p}}.nc", p=points(sweep))


def analysis_files(sweep):
    return expand(f"{RESULTS}/analysis/{sweep}/{{p}}.nc", p=points(sweep))


def movie_points(sweep):
    chosen = SWEEPS[sweep].get("movie", [])
    return points(sweep) if chosen == "all" else list(chosen)


def run_figure_files(sweep):
    """{point: png} of the sweep's per-run figure (its kind's run_figure), or {}."""
    fig = kind_of(SWEEPS[sweep]).run_figure
    if fig is None:
        return {}
    return {p: f"{RESULTS}/figures/{sweep}/{fig.name}/{p}.png" for p in points(sweep)}


def figure_inputs(sweep):
    """The files the figures of one sweep read: the union of the `needs` of its
    sphlab.study.Figures (and of its kind's per-run figure)."""
    spec = SWEEPS[sweep]
    figures = figures_of(spec) + [f for f in [kind_of(spec).run_figure] if f]
    needs = {need for fig in figures for need in fig.needs}
    base = f"{RESULTS}/analysis/{sweep}"
    files = {}
    if "sweep" in needs:
        files["sweep"] = f"{base}/sweep.nc"
    if "summary" in needs:
        files["summary"] = f"{base}/summary.csv"
    if "analyses" in needs:
        files["analyses"] = analysis_files(sweep)
    if "runs" in needs:
        files["runs"] = run_files(sweep)
    if "validation" in needs:
        files["validation"] = f"{base}/validation_points.csv"
    if "experiment" in needs:
        files["surge"] = config["experiment"]["surge"]
        files["height"] = config["experiment"]["height"]
    if "snapshot_run" in needs:
        files["snapshot_run"] = (
            f"{RESULTS}/runs/{sweep}/{spec['snapshots']['point']}.nc"
        )
    return files


def figure_file(sweep, name, ext):
    return f"{RESULTS}/figures/{sweep}/{name}.{ext}"


def figure_files(sweep, exts=("png", "pdf")):
    return [
        figure_file(sweep, f.name, ext)
        for f in figures_of(SWEEPS[sweep])
        for ext in exts
    ]


def caption_file(sweep, name):
    """The caption of one figure in the Snakemake HTML report, written with the figure;
    absolute, as report() reads caption paths relative to the rule file otherwise.
    (name: the figure's, or <run figure>/<point> for a per-run figure.)"""
    return os.path.abspath(f"{RESULTS}/report/captions/{sweep}/{name}.rst")


def report_sweeps():
    """What the report section of each sweep reads (paths, spec, scenario)."""
    out = []
    for s, spec in SWEEPS.items():
        needs = kind_of(spec).report_needs
        entry = {
            "name": s,
            "spec": spec,
            "scenario": next(iter(RESOLVED[s].values())).scenario,
            "summary": f"{RESULTS}/analysis/{s}/summary.csv",
        }
        if "analyses" in needs:
            entry["analyses"] = dict(zip(points(s), analysis_files(s)))
        if "validation" in needs:
            entry["validation"] = f"{RESULTS}/analysis/{s}/validation.csv"
        out.append(entry)
    return out


def study_files():
    """The study's files (STUDY_FILES of the Snakefile), relative to the workflow's
    directory where they lie below it."""
    out = []
    for f in STUDY_FILES:
        path = os.path.abspath(f)
        rel = os.path.relpath(path)
        out.append(rel if not rel.startswith("..") else path)
    return out


def rerun_command():
    """The command that makes this study again: snakemake with this invocation's config
    files (one --configfile list: Snakemake keeps only the last of repeated flags) and
    --config values, quoted for a POSIX shell."""
    import json

    files = [
        os.path.relpath(f) if not os.path.relpath(f).startswith("..") else str(f)
        for f in map(os.path.abspath, map(str, workflow.overwrite_configfiles))
    ]
    values = [
        f"{k}={v if isinstance(v, str) else json.dumps(v)}"
        for k, v in (workflow.config_settings.config or {}).items()
    ]
    words = ["snakemake", "-j2"]
    words += ["--configfile", *files] if files else []
    words += ["--config", *values] if values else []
    return " ".join(shlex.quote(w) for w in words)


# The report names it; through the environment, as the checkpoint interval, because a
# --config value that changes no result must not rerun the report. Jobs run by the
# controller (the report is one of its local rules) get the controller's invocation.
if workflow.is_main_process:
    os.environ.update(SPHLAB_RERUN_COMMAND=rerun_command())


def study_outputs():
    out = [f"{RESULTS}/analysis/summary.csv", f"{RESULTS}/report/report.md"]
    if PDF_ENGINE is None:
        out.append(f"{RESULTS}/report/report.pdf")
    for sweep in SWEEPS:
        out.append(f"{RESULTS}/analysis/{sweep}/sweep.nc")
        # every point's analysis is a target: a point added to a sweep that has run is
        # then a missing output, and its run and the sweep's analysis are scheduled
        # (Snakemake reruns a job only for the outputs asked of it, and checks no
        # params or input changes of a job with an output it has no metadata for)
        out += analysis_files(sweep)
        out += run_files(sweep)  # a run record deleted by hand is made again
        out += figure_files(sweep)
        out += expand(
            f"{RESULTS}/movies/{sweep}/{{p}}.{{ext}}",
            p=movie_points(sweep),
            ext=["mp4", "gif"],
        )
        out += list(run_figure_files(sweep).values())
    return out
