# One job per sweep analyses all of its runs (sphlab and xarray imported once), then
# writes the sweep's table and Dataset: a rule per sweep, generated from the study, since
# each sweep has its own points.
for _sweep in SWEEPS:

    rule:
        name:
            f"analyse_{_sweep}"
        input:
            runs=run_files(_sweep),
        output:
            analyses=analysis_files(_sweep),
            csv=f"{RESULTS}/analysis/{_sweep}/summary.csv",
            nc=f"{RESULTS}/analysis/{_sweep}/sweep.nc",
        log:
            f"{RESULTS}/logs/analyse/{_sweep}.log",
        conda:
            "../envs/sphlab.yaml"
        resources:
            **analyse_resources(_sweep),
        params:
            dims=list(SWEEPS[_sweep]["grid"]),
            grid=SWEEPS[_sweep]["grid"],
            points=points(_sweep),
            sweep=_sweep,
        script:
            "../scripts/analyse_sweep.py"


rule study_summary:
    """Every run of every sweep in one table."""
    input:
        expand(f"{RESULTS}/analysis/{{sweep}}/summary.csv", sweep=list(SWEEPS)),
    output:
        report(
            f"{RESULTS}/analysis/summary.csv",
            caption="../report/summary.rst",
            category="Tables",
        ),
    log:
        f"{RESULTS}/logs/study_summary.log",
    conda:
        "../envs/sphlab.yaml"
    resources:
        mem_mb=500,
        runtime=5,
    script:
        "../scripts/study_summary.py"


rule validation:
    """RMS of Z_sim - Z_exp (Table 2) and H_sim - H_exp (Table 6), raw and gate-shifted."""
    input:
        runs=lambda w: analysis_files(w.sweep),
        surge=config["experiment"]["surge"],
        height=config["experiment"]["height"],
    output:
        csv=f"{RESULTS}/analysis/{{sweep}}/validation.csv",
        points=f"{RESULTS}/analysis/{{sweep}}/validation_points.csv",
    log:
        f"{RESULTS}/logs/validation/{{sweep}}.log",
    conda:
        "../envs/sphlab.yaml"
    resources:
        mem_mb=500,
        runtime=5,
    params:
        shift=config["experiment"]["gate_shift_T"],
        points=lambda w: points(w.sweep),
    script:
        "../scripts/validation.py"
