rule report:
    """The written report (Markdown; PDF too where pandoc and LaTeX are installed)."""
    input:
        template="report/template.md",
        summary=f"{RESULTS}/analysis/summary.csv",
        kappa_mu=f"{RESULTS}/analysis/kappa_mu/summary.csv",
        beta=f"{RESULTS}/analysis/beta/summary.csv",
        mixing=f"{RESULTS}/analysis/mixing/summary.csv",
        circle=f"{RESULTS}/analysis/circle/summary.csv",
        mixing_analyses=analysis_files("mixing"),
        validation=lambda w: f"{RESULTS}/analysis/{validation_sweeps()[0]}/validation.csv",
        figures=expand(f"{RESULTS}/figures/{{f}}.png", f=FIGURES),
    output:
        md=report(
            f"{RESULTS}/report/report.md",
            caption="../report/report.rst",
            category="Report",
        ),
    log:
        f"{RESULTS}/logs/report.log",
    conda:
        "../envs/sphlab.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        points=points("mixing"),
        settings={
            "gate_shift_T": config["experiment"]["gate_shift_T"],
            "kappa_slice_mu": config["figures"]["kappa_slice_mu"],
            "mu_slice_kappa": config["figures"]["mu_slice_kappa"],
            "figdir": "../figures",
        },
    script:
        "../scripts/report.py"
