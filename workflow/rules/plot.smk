rule fig_dam_break_snapshots:
    input:
        run=f"{RESULTS}/runs/{config['figures']['snapshot_run']}.nc",
    output:
        report(
            expand(
                f"{RESULTS}/figures/dam_break_snapshots.{{fmt}}", fmt=["png", "pdf"]
            ),
            caption="../report/dam_break_snapshots.rst",
            category="Dam break",
        ),
    log:
        f"{RESULTS}/logs/figures/dam_break_snapshots.log",
    conda:
        "../envs/sphlab.yaml"
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        times=config["figures"]["snapshot_times"],
    script:
        "../scripts/fig_snapshots.py"


rule fig_sweep_curves:
    """Energy and compressibility curves of the kappa x mu and beta sweeps, wall losses."""
    input:
        kappa_mu=f"{RESULTS}/analysis/kappa_mu/sweep.nc",
        beta=f"{RESULTS}/analysis/beta/sweep.nc",
        beta_table=f"{RESULTS}/analysis/beta/summary.csv",
    output:
        report(
            expand(
                f"{RESULTS}/figures/{{f}}.{{fmt}}",
                f=[
                    "energy_by_kappa",
                    "energy_by_mu",
                    "energy_by_beta",
                    "wall_losses",
                    "compressibility_by_kappa",
                ],
                fmt=["png", "pdf"],
            ),
            caption="../report/sweep_curves.rst",
            category="Sweeps",
        ),
    log:
        f"{RESULTS}/logs/figures/sweep_curves.log",
    conda:
        "../envs/sphlab.yaml"
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        kappa_slice_mu=config["figures"]["kappa_slice_mu"],
        mu_slice_kappa=config["figures"]["mu_slice_kappa"],
    script:
        "../scripts/fig_sweep_curves.py"


rule fig_stability_map:
    input:
        f"{RESULTS}/analysis/kappa_mu/summary.csv",
    output:
        report(
            expand(f"{RESULTS}/figures/stability_map.{{fmt}}", fmt=["png", "pdf"]),
            caption="../report/stability_map.rst",
            category="Sweeps",
        ),
    log:
        f"{RESULTS}/logs/figures/stability_map.log",
    conda:
        "../envs/sphlab.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    script:
        "../scripts/fig_stability_map.py"


rule fig_mixing:
    input:
        analyses=analysis_files("mixing"),
        runs=run_files("mixing"),
    output:
        report(
            expand(
                f"{RESULTS}/figures/{{f}}.{{fmt}}",
                f=["mixing_index", "mixing_com", "mixing_snapshots"],
                fmt=["png", "pdf"],
            ),
            caption="../report/mixing.rst",
            category="Two fluids",
        ),
    log:
        f"{RESULTS}/logs/figures/mixing.log",
    conda:
        "../envs/sphlab.yaml"
    resources:
        mem_mb=3000,
        runtime=10,
    params:
        points=points("mixing"),
    script:
        "../scripts/fig_mixing.py"


rule fig_validation:
    input:
        analyses=lambda w: analysis_files(validation_sweeps()[0]),
        points=lambda w: f"{RESULTS}/analysis/{validation_sweeps()[0]}/validation_points.csv",
        surge=config["experiment"]["surge"],
        height=config["experiment"]["height"],
    output:
        report(
            expand(
                f"{RESULTS}/figures/{{f}}.{{fmt}}",
                f=["validation_front", "validation_height", "validation_error"],
                fmt=["png", "pdf"],
            ),
            caption="../report/validation.rst",
            category="Dam break",
        ),
    log:
        f"{RESULTS}/logs/figures/validation.log",
    conda:
        "../envs/sphlab.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        points=lambda w: points(validation_sweeps()[0]),
        shift=config["experiment"]["gate_shift_T"],
    script:
        "../scripts/fig_validation.py"


rule fig_validation_error_run:
    """The error against experiment of one run of a validation sweep."""
    input:
        points=f"{RESULTS}/analysis/{{sweep}}/validation_points.csv",
    output:
        report(
            f"{RESULTS}/figures/validation_error/{{sweep}}/{{point}}.png",
            caption="../report/validation_error_run.rst",
            category="Dam break",
        ),
    log:
        f"{RESULTS}/logs/figures/validation_error/{{sweep}}/{{point}}.log",
    conda:
        "../envs/sphlab.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    script:
        "../scripts/fig_validation_error_run.py"


rule fig_circle:
    """Sloshing in the circular domain: snapshots, energy and the largest radius."""
    input:
        analyses=analysis_files("circle"),
        runs=run_files("circle"),
    output:
        report(
            expand(
                f"{RESULTS}/figures/{{f}}.{{fmt}}",
                f=["circle_snapshots", "circle_energy"],
                fmt=["png", "pdf"],
            ),
            caption="../report/circle.rst",
            category="Circular domain",
        ),
    log:
        f"{RESULTS}/logs/figures/circle.log",
    conda:
        "../envs/sphlab.yaml"
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        points=points("circle"),
    script:
        "../scripts/fig_circle.py"


rule fig_showcase:
    """The showcase: snapshots coloured by fluid, with the obstacles drawn."""
    input:
        runs=run_files("showcase"),
    output:
        report(
            expand(
                f"{RESULTS}/figures/showcase_snapshots.{{fmt}}", fmt=["png", "pdf"]
            ),
            caption="../report/showcase.rst",
            category="Showcase",
        ),
    log:
        f"{RESULTS}/logs/figures/showcase.log",
    conda:
        "../envs/sphlab.yaml"
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        points=points("showcase"),
    script:
        "../scripts/fig_showcase.py"


rule fig_open:
    """Jets and the open-boundary tunnel: snapshots and the population / mass fluxes."""
    input:
        runs=run_files("jet") + run_files("tunnel"),
    output:
        report(
            expand(
                f"{RESULTS}/figures/{{f}}.{{fmt}}",
                f=["open_snapshots", "open_population"],
                fmt=["png", "pdf"],
            ),
            caption="../report/open.rst",
            category="Open boundaries",
        ),
    log:
        f"{RESULTS}/logs/figures/open.log",
    conda:
        "../envs/sphlab.yaml"
    resources:
        mem_mb=2000,
        runtime=10,
    params:
        labels=[f"jet {p}" for p in points("jet")]
        + [f"tunnel {p}" for p in points("tunnel")],
    script:
        "../scripts/fig_open.py"
