"""Movies (MP4, H.264 via imageio-ffmpeg) and small GIF previews of a run record."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import xarray as xr

from sphlab.io import file_mode, temp_prefix
from sphlab.plotting import draw_boundary, fluid_handles, scatter_frame, text_width, wrap_words

# where a frame's plot and its key (the colour bar of the speed, the legend of the fluids)
# go, in figure fractions
PLOT_AXES = (0.08, 0.1, 0.72, 0.82)
KEY_AXES = (0.83, 0.1, 0.025, 0.82)
# what a frameless legend adds to the width of its text, in font sizes (ems): the border
# and axes pads (0.4 + 0.5), the marker (handlelength 2.0), the gap to the text (0.8), with
# 0.5 to spare
LEGEND_SPACE_EM = 4.2
# the shortest delay of a GIF frame that viewers honour (browsers show shorter ones at
# 100 ms): above 100 fps a preview plays slower than its movie
GIF_MIN_DELAY_MS = 20


def draw_key(fig, ds: xr.Dataset, color_by: str, speed_scatter) -> None:
    """The key of a frame, right of the plot: a colour bar of |v| (m s-1) for frames
    coloured by speed, a legend naming each fluid's colour for frames coloured by fluid."""
    if color_by == "speed":
        bar = fig.colorbar(speed_scatter, cax=fig.add_axes(KEY_AXES))
        bar.set_label("|v| (m s$^{-1}$)")
        return
    handles = fluid_handles([ds])
    left = KEY_AXES[0] - 0.01
    # the room right of the plot, less the marker and the gaps a legend puts around it
    room = fig.get_figwidth() * (1.0 - left)
    for fontsize in (9, 8, 7, 6):
        text_room = room - (LEGEND_SPACE_EM * fontsize) / 72.0
        labels = [wrap_words(h.get_label(), text_room, fontsize) for h in handles]
        if all(text_width(line, fontsize) <= text_room
               for label in labels for line in label.splitlines()):
            break
    else:  # a word too wide even at 6 pt is broken between characters
        labels = ["\n".join(_break_chars(line, text_room, fontsize)
                            for line in label.splitlines()) for label in labels]
    for h, label in zip(handles, labels, strict=True):
        h.set_label(label)
    fig.legend(handles=handles, loc="center left", fontsize=fontsize,
               bbox_to_anchor=(left, 0.5), markerscale=1.5, frameon=False)


def speed_scale(ds: xr.Dataset) -> float:
    """The top of a movie's colour scale of |v| (m s-1): the 99.5th percentile of the speed
    over every frame and particle, or 1 where no particle moves (or none is left)."""
    speed = np.hypot(ds["u"].values, ds["v"].values)
    top = float(np.nanpercentile(speed, 99.5)) if np.isfinite(speed).any() else 0.0
    return top if top > 0.0 else 1.0


def _break_chars(line: str, width: float, fontsize: float) -> str:
    """``line`` in pieces no wider than ``width`` inches (at least one character each)."""
    pieces, cur = [], ""
    for ch in line:
        if cur and text_width(cur + ch, fontsize) > width:
            pieces.append(cur)
            cur = ch
        else:
            cur += ch
    return "\n".join(pieces + [cur])


def _frames(ds: xr.Dataset, max_frames: int, color_by: str, size_px=(640, 480),
            title: str | None = None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xmin, xmax, ymin, ymax = (float(v) for v in np.atleast_1d(ds.attrs["domain"]))
    idx = frame_indices(ds.sizes["time"], max_frames)
    dpi = 80
    fig = plt.figure(figsize=(size_px[0] / dpi, size_px[1] / dpi), dpi=dpi)
    ax = fig.add_axes(PLOT_AXES)
    size = max(0.5, 6000.0 / max(ds.sizes["particle"], 1))
    vmax = speed_scale(ds) if color_by == "speed" else None
    pad = 0.02 * (xmax - xmin)
    speed_scatter = scatter_frame(ax, ds, idx[0], color_by=color_by, size=size, vmax=vmax)
    scatters = list(ax.collections)
    draw_key(fig, ds, color_by, speed_scatter)
    draw_boundary(ax, ds.attrs, lw=2)
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(ymin - pad, ymax + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    title_text = ax.set_title(_frame_title(ds, idx[0], title, color_by))
    # The static part (axes, ticks, labels) is rendered once; each frame restores it and
    # draws, in the order of a full draw, the particles, the walls, the spines and the
    # title. The ticks point outwards and the particles stay within the padded domain, so
    # no particle overlaps a tick and the frames equal full redraws pixel for pixel.
    moving = scatters + list(ax.patches) + list(ax.spines.values()) + [title_text]
    for a in moving[:-1]:
        a.set_visible(False)
    title_text.set_text("")  # an invisible title would move: matplotlib places it anew
    fig.canvas.draw()
    background = fig.canvas.copy_from_bbox(fig.bbox)
    for a in moving[:-1]:
        a.set_visible(True)
    for k, i in enumerate(idx):
        if k:
            _move_particles(scatters, ds, i, color_by)
        title_text.set_text(_frame_title(ds, i, title, color_by))
        fig.canvas.restore_region(background)
        for a in moving:
            ax.draw_artist(a)
        yield np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
    plt.close(fig)


def _frame_title(ds: xr.Dataset, i: int, title: str | None, color_by: str) -> str:
    return (f"{title or ds.attrs.get('scenario', '')}  t = {float(ds['time'][i]):.3f} s"
            + ("  (colour: speed)" if color_by == "speed" else "  (colour: fluid)"))


def _move_particles(scatters, ds: xr.Dataset, i: int, color_by: str) -> None:
    """Give the scatters drawn by ``scatter_frame`` the positions (and speeds) of frame
    ``i``: one scatter coloured by speed, or one per fluid id in ascending order."""
    xy = np.column_stack([ds["x"].isel(time=i).values, ds["y"].isel(time=i).values])
    if color_by == "speed":
        scatters[0].set_offsets(xy)
        scatters[0].set_array(np.hypot(ds["u"].isel(time=i).values,
                                       ds["v"].isel(time=i).values))
        return
    fluid = ds["fluid"].values
    for sc, f in zip(scatters, np.unique(fluid)):
        sc.set_offsets(xy[fluid == f])


def write_movie(ds: xr.Dataset, mp4: str | os.PathLike, gif: str | os.PathLike | None,
                fps: int = 20, max_frames: int = 120, color_by: str | None = None,
                title: str | None = None,
                progress: Callable[[int, int], None] | None = None,
                check: Callable[[], None] | None = None,
                renaming: Callable[[], contextlib.AbstractContextManager] | None = None) -> int:
    """Render the run to an MP4 and (``gif`` not None) a half-size GIF preview of every 2nd
    frame. Both are written to temporary files beside their targets and renamed only when
    both are complete, so an error or an interrupt leaves neither changed.

    color_by: 'fluid' or 'speed' (default: fluid when there are several fluids).
    title: the text before the time in each frame's title (default: the scenario; the
    workflow gives sweep and point). progress(k, n) is called after each rendered frame;
    check() after each frame, after each file and just before the renames (it raises to
    stop: a signal's exception that a C extension or the encoder's pipe swallowed is seen
    there, before anything is replaced). ``renaming()``: the context the renames run in
    (the CLI's notes a signal there instead of raising, so both files or neither are
    replaced). Returns the number of frames.
    """
    import imageio.v3 as iio

    if color_by is None:
        color_by = "fluid" if len(np.unique(ds["fluid"].values)) > 1 else "speed"
    n_t = ds.sizes["time"]
    n = len(frame_indices(n_t, max_frames))
    frames = []
    for frame in _frames(ds, max_frames, color_by, title=title):
        frames.append(frame)
        if progress is not None:
            progress(len(frames), n)
        if check is not None:
            check()
    targets = [(Path(mp4), ".mp4", lambda tmp: _write_mp4(tmp, frames, fps))]
    if gif is not None:
        small = [half_size(f) for f in frames[::2]]
        delay = max(2000 / fps, GIF_MIN_DELAY_MS)  # two movie frames a preview frame
        targets.append((Path(gif), ".gif", lambda tmp: iio.imwrite(
            tmp, np.stack(small), extension=".gif", duration=delay, loop=0)))
    temps = []
    try:
        for target, suffix, write in targets:
            try:
                target.parent.mkdir(parents=True, exist_ok=True)
                fd, tmp = tempfile.mkstemp(prefix=temp_prefix(target, 12 + len(suffix)),
                                           suffix=suffix, dir=target.parent)
                os.close(fd)
                temps.append(Path(tmp))
                os.chmod(tmp, file_mode())
                write(Path(tmp))
            except OSError as exc:  # named by its target, not by the temporary file
                raise OSError(exc.errno, exc.strerror or str(exc), str(target)) from exc
            if check is not None:
                check()
        with (renaming or contextlib.nullcontext)():
            for (target, _, _), tmp in zip(targets, temps):
                os.replace(tmp, target)
    finally:
        for tmp in temps:
            tmp.unlink(missing_ok=True)
    return len(frames)


def half_size(frame: np.ndarray) -> np.ndarray:
    """An RGB frame at half its width and height, each pixel the mean of a 2 x 2 block
    (a box filter: taking every second pixel lost most particles and the text's strokes)."""
    h, w = frame.shape[0] // 2 * 2, frame.shape[1] // 2 * 2
    blocks = frame[:h, :w].reshape(h // 2, 2, w // 2, 2, -1).astype(np.uint16)
    return ((blocks.sum(axis=(1, 3)) + 2) // 4).astype(np.uint8)


def frame_indices(n_t: int, max_frames: int) -> np.ndarray:
    """The saved frames a movie of at most ``max_frames`` shows, evenly spread from the
    first to the last."""
    return np.unique(np.linspace(0, n_t - 1, min(max_frames, n_t)).round().astype(int))


def _write_mp4(path, frames, fps):
    import imageio

    with imageio.get_writer(path, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                            macro_block_size=16, pixelformat="yuv420p") as writer:
        for f in frames:
            writer.append_data(f)
