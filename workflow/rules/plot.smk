rule figure:
    """One figure of one sweep, as the sweep's kind declares it (sphlab.study.KINDS)."""
    input:
        unpack(figure_inputs),
    output:
        png=report(
            f"{RESULTS}/figures/{{sweep}}/{{figure}}.png",
            caption="../report/figure.rst",
            category="Figures",
            subcategory="{sweep}",
            labels={"sweep": "{sweep}", "figure": "{figure}"},
        ),
        pdf=f"{RESULTS}/figures/{{sweep}}/{{figure}}.pdf",
    log:
        f"{RESULTS}/logs/figures/{{sweep}}/{{figure}}.log",
    conda:
        "../envs/sphlab.yaml"
    resources:
        mem_mb=3000,
        runtime=10,
    params:
        spec=lambda w: SWEEPS[w.sweep],
        draw=lambda w: figure_of(SWEEPS[w.sweep], w.figure).draw,
        caption=lambda w: figure_of(SWEEPS[w.sweep], w.figure).caption,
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
