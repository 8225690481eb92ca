"""Movies (MP4, H.264 via imageio-ffmpeg) and small GIF previews of a run record."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import xarray as xr

from sphlab.io import file_mode
from sphlab.plotting import OKABE_ITO, draw_boundary


def _frames(ds: xr.Dataset, max_frames: int, color_by: str, size_px=(640, 480)):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xmin, xmax, ymin, ymax = (float(v) for v in np.atleast_1d(ds.attrs["domain"]))
    n_t = ds.sizes["time"]
    idx = np.unique(np.linspace(0, n_t - 1, min(max_frames, n_t)).round().astype(int))
    dpi = 80
    fig = plt.figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    ax = fig.add_axes([0.1, 0.1, 0.85, 0.82])
    fluid = ds["fluid"].values
    colors = np.array([OKABE_ITO[f % len(OKABE_ITO)] for f in fluid])
    size = max(0.5, 6000.0 / max(ds.sizes["particle"], 1))
    vmax = None
    if color_by == "speed":
        speed = np.hypot(ds["u"].values, ds["v"].values)
        vmax = float(np.nanpercentile(speed, 99.5)) or 1.0
    for i in idx:
        ax.clear()
        x = ds["x"].isel(time=i).values
        y = ds["y"].isel(time=i).values
        if color_by == "speed":
            sp = np.hypot(ds["u"].isel(time=i).values, ds["v"].isel(time=i).values)
            ax.scatter(x, y, s=size, c=sp, cmap="cividis", vmin=0, vmax=vmax, linewidths=0)
        else:
            ax.scatter(x, y, s=size, c=colors, linewidths=0)
        draw_boundary(ax, ds.attrs, lw=2)
        pad = 0.02 * (xmax - xmin)
        ax.set_xlim(xmin - pad, xmax + pad)
        ax.set_ylim(ymin - pad, ymax + pad)
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(f"{ds.attrs.get('scenario', '')}  t = {float(ds['time'][i]):.3f} s"
                     + ("  (colour: speed)" if color_by == "speed" else "  (colour: fluid)"))
        fig.canvas.draw()
        yield np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)


def write_movie(ds: xr.Dataset, mp4: str | os.PathLike, gif: str | os.PathLike,
                fps: int = 20, max_frames: int = 120, color_by: str | None = None) -> int:
    """Render the run to an MP4 and a half-size GIF preview (every 2nd frame); atomic.

    color_by: 'fluid' or 'speed' (default: fluid when there are several fluids).
    Returns the number of frames.
    """
    import imageio.v3 as iio

    if color_by is None:
        color_by = "fluid" if len(np.unique(ds["fluid"].values)) > 1 else "speed"
    frames = list(_frames(ds, max_frames, color_by))
    out = []
    for target, data, kw in (
        (Path(mp4), frames, {}),
        (Path(gif), [f[::2, ::2] for f in frames[::2]], {"duration": 2000 / fps, "loop": 0}),
    ):
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=target.suffix,
                                   dir=target.parent)
        os.close(fd)
        os.chmod(tmp, file_mode())
        try:
            if target.suffix == ".mp4":
                _write_mp4(tmp, data, fps)
            else:
                iio.imwrite(tmp, np.stack(data), extension=".gif", **kw)
            os.replace(tmp, target)
        finally:
            Path(tmp).unlink(missing_ok=True)
        out.append(target)
    return len(frames)


def _write_mp4(path, frames, fps):
    import imageio

    with imageio.get_writer(path, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                            macro_block_size=16, pixelformat="yuv420p") as writer:
        for f in frames:
            writer.append_data(f)
