# One job per sweep draws all of its figures (the data read once, matplotlib imported
# once): a rule per sweep, generated from the study, since each sweep's kind has its own
# figures. Each figure's caption in the HTML report is written beside it by the job.
for _sweep, _spec in SWEEPS.items():
    _figures = figures_of(_spec)
    if not _figures:
        continue

    rule:
        name:
            f"figures_{_sweep}"
        input:
            **figure_inputs(_sweep),
        output:
            **{
                f"png_{f.name}": report(
                    figure_file(_sweep, f.name, "png"),
                    caption=caption_file(_sweep, f.name),
                    category="Figures",
                    subcategory=_sweep,
                    labels={"sweep": _sweep, "figure": f.name},
                )
                for f in _figures
            },
            **{f"pdf_{f.name}": figure_file(_sweep, f.name, "pdf") for f in _figures},
            **{f"caption_{f.name}": caption_file(_sweep, f.name) for f in _figures},
        log:
            f"{RESULTS}/logs/figures/{_sweep}.log",
        conda:
            "../envs/sphlab.yaml"
        resources:
            mem_mb=3000,
            runtime=20,
        params:
            sweep=_sweep,
            spec=_spec,
            figures=[
                {"name": f.name, "draw": f.draw, "caption": f.caption}
                for f in _figures
            ],
            settings={"gate_shift_T": config["experiment"]["gate_shift_T"]},
        script:
            "../scripts/figure.py"


rule fig_validation_error_run:
    """The error against experiment of one run of a validation sweep."""
    input:
        points=f"{RESULTS}/analysis/{{sweep}}/validation_points.csv",
    output:
        report(
            f"{RESULTS}/figures/{{sweep}}/validation_error/{{point}}.png",
            caption="../report/validation_error_run.rst",
            category="Figures",
            subcategory="{sweep}",
            labels={
                "sweep": "{sweep}",
                "figure": "validation_error",
                "point": "{point}",
            },
        ),
    log:
        f"{RESULTS}/logs/figures/{{sweep}}/validation_error/{{point}}.log",
    conda:
        "../envs/sphlab.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    script:
        "../scripts/fig_validation_error_run.py"
