rule report:
    """The written report (Markdown): one section per sweep, from its kind's template in
    report/sections/."""
    input:
        template="report/template.md",
        sections=expand(
            "report/sections/{kind}.md",
            kind=sorted({kind_of(spec).name for spec in SWEEPS.values()}),
        ),
        summary=f"{RESULTS}/analysis/summary.csv",
        tables=expand(f"{RESULTS}/analysis/{{s}}/summary.csv", s=list(SWEEPS)),
        analyses=[p for sw in report_sweeps() for p in sw.get("analyses", {}).values()],
        validation=[sw["validation"] for sw in report_sweeps() if "validation" in sw],
        figures=[f for s in SWEEPS for f in figure_files(s, exts=("png",))],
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
        sweeps=report_sweeps(),
        settings={
            "gate_shift_T": config["experiment"]["gate_shift_T"],
            "figdir": "../figures",
            "study_files": study_files(),
        },
    script:
        "../scripts/report.py"


rule report_pdf:
    """The written report as a PDF (pandoc -> Typst -> typst, all from the package index;
    in the study's targets only where those engines import, see PDF_ENGINE in common.smk).
    """
    input:
        md=f"{RESULTS}/report/report.md",
        figures=[f for s in SWEEPS for f in figure_files(s, exts=("png",))],
    output:
        report(
            f"{RESULTS}/report/report.pdf",
            caption="../report/report.rst",
            category="Report",
        ),
    log:
        f"{RESULTS}/logs/report_pdf.log",
    conda:
        "../envs/sphlab.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    script:
        "../scripts/report_pdf.py"
