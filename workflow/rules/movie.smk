rule movie:
    """MP4 (H.264) and a small GIF preview of one run, with every boundary drawn."""
    input:
        f"{RESULTS}/runs/{{sweep}}/{{point}}.nc",
    output:
        mp4=report(
            f"{RESULTS}/movies/{{sweep}}/{{point}}.mp4",
            caption="../report/movie.rst",
            category="Movies",
            subcategory="{sweep}",
            labels={"sweep": "{sweep}", "point": "{point}"},
        ),
        gif=f"{RESULTS}/movies/{{sweep}}/{{point}}.gif",
    log:
        f"{RESULTS}/logs/movies/{{sweep}}/{{point}}.log",
    conda:
        "../envs/sphlab.yaml"
    resources:
        mem_mb=movie_mem_mb,
        runtime=movie_runtime,
    params:
        fps=config["movies"]["fps"],
        max_frames=config["movies"]["max_frames"],
        title=lambda w: f"{w.sweep} {w.point}",
    script:
        "../scripts/movie.py"
