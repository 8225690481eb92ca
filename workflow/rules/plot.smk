# One job per sweep draws all of its figures (the data read once, matplotlib imported
# once): a rule per sweep, generated from the study, since each sweep's kind has its own
# figures. Each figure's caption in the HTML report is written beside it by the job.
for _sweep, _spec in SWEEPS.items():
    _figures = figures_of(_spec)
    _run_figure = kind_of(_spec).run_figure
    _runs = list(run_figure_files(_sweep).items())
    if not _figures and not _runs:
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
            **{
                f"run_{i}": report(
                    png,
                    caption=caption_file(_sweep, f"{_run_figure.name}/{p}"),
                    category="Figures",
                    subcategory=_sweep,
                    labels={"sweep": _sweep, "figure": _run_figure.name, "point": p},
                )
                for i, (p, png) in enumerate(_runs)
            },
            **{
                f"run_caption_{i}": caption_file(_sweep, f"{_run_figure.name}/{p}")
                for i, (p, png) in enumerate(_runs)
            },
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
            run_figure=(
                {
                    "name": _run_figure.name,
                    "draw": _run_figure.draw,
                    "caption": _run_figure.caption,
                }
                if _runs
                else None
            ),
            run_points=[p for p, _ in _runs],
            settings={"gate_shift_T": config["experiment"]["gate_shift_T"]},
        script:
            "../scripts/figure.py"
