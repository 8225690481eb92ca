"""movie rule: MP4 + GIF preview of one run, titled by sweep and point."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir)))  # noqa: F821
from _log import redirect  # noqa: E402

import sphlab  # noqa: E402

sm = snakemake  # noqa: F821
redirect(sm)

with sphlab.open_run(sm.input[0]) as ds:
    n = sphlab.movie.write_movie(ds.load(), sm.output.mp4, sm.output.gif, fps=sm.params.fps,
                                 max_frames=sm.params.max_frames, title=sm.params.title)
print(f"{n} frames")
