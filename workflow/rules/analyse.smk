rule analyse_run:
    """Time series of one run: front, column height, energies, compressibility, mixing."""
    input:
        f"{RESULTS}/runs/{{sweep}}/{{point}}.nc",
    output:
        f"{RESULTS}/analysis/{{sweep}}/{{point}}.nc",
    log:
        f"{RESULTS}/logs/analyse/{{sweep}}/{{point}}.log",
    conda:
        "../envs/sphlab.yaml"
    resources:
        mem_mb=2000,
        runtime=10,
    script:
        "../scripts/analyse_run.py"


rule sweep_table:
    """One tidy CSV row per run and one Dataset with the swept parameters as dimensions."""
    input:
        lambda w: analysis_files(w.sweep),
    output:
        csv=f"{RESULTS}/analysis/{{sweep}}/summary.csv",
        nc=f"{RESULTS}/analysis/{{sweep}}/sweep.nc",
    log:
        f"{RESULTS}/logs/sweep_table/{{sweep}}.log",
    conda:
        "../envs/sphlab.yaml"
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        dims=lambda w: list(SWEEPS[w.sweep]["grid"]),
        points=lambda w: points(w.sweep),
        sweep=lambda w: w.sweep,
    script:
        "../scripts/sweep_table.py"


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
