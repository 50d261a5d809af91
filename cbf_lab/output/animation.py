"""Fig. 2 and Fig. 4 as animations: every recorded state of a run, one frame each.

The paper shows each experiment as four snapshots (Fig. 2a-d for S1, Fig. 4a-d for S2). An
animation shows the whole run instead: the robot, its trajectory so far, the obstacles with
their paths and collision points, and the goal, drawn with
:func:`cbf_lab.output.plotting.draw_scene`, one frame per ``every`` recorded states (0.1 s
each), the paper's snapshot times always included and marked in the frame's title. Only a run
of the paper's own S1 or S2 is titled "Fig. 2" / "Fig. 4" (:func:`~cbf_lab.output.plotting.paper_figures`).

Frames are rendered with matplotlib's Agg canvas (no pyplot) and written with Pillow:

- :func:`frames` the frames as :class:`PIL.Image.Image` objects (RGB);
- :func:`encode` the animation as bytes, ``"gif"`` (GIF) or ``"png"`` (animated PNG, APNG);
- :func:`save` the animation to a ``.gif`` or ``.png`` file, written atomically;
- :func:`show` an :class:`IPython.display.Image` for a notebook cell.

In the notebooks the animation is shown as an animated PNG: nbval (strict) does not compare
``image/png`` outputs, so the cell needs no ``NBVAL_IGNORE_OUTPUT`` marker, and browsers play
APNG in an ``<img>`` as they play a GIF. nbval *does* compare ``image/gif`` outputs.
"""

from __future__ import annotations

import io
import math
from pathlib import Path
from typing import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

from cbf_lab.errors import StateError
from cbf_lab.files import atomic_write
from cbf_lab.output.plotting import draw_scene, paper_figures, scene_extent
from cbf_lab.record import Record

__all__ = ["FORMATS", "frame_figure", "frame_indices", "frames", "encode", "save", "show"]

#: Output formats and the Pillow format name each is written with.
FORMATS = {"gif": "GIF", "png": "PNG"}


def _check_positive_int(name: str, value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise StateError(f"animation: {name} must be an integer >= 1, got {value!r}")
    return int(value)


def _check_positive_float(name: str, value: float) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise StateError(f"animation: {name} must be a finite number > 0, got {value!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise StateError(f"animation: {name} must be a finite number > 0, got {value!r}")
    return v


def frame_figure(lo: np.ndarray, hi: np.ndarray, width: float, dpi: float) -> tuple[Figure, FigureCanvasAgg, Axes]:
    """The figure every animation frame is drawn into: ``width`` inches wide, as high as the (2,)
    world window ``lo``..``hi`` (m) needs (at least 2 in), one axes, an Agg canvas to render it."""
    height = max(2.0, width * float(hi[1] - lo[1]) / float(hi[0] - lo[0]) + 0.6)
    fig = Figure(figsize=(width, height), dpi=dpi)
    fig.subplots_adjust(left=0.12, right=0.97, bottom=0.1, top=0.92)
    return fig, FigureCanvasAgg(fig), fig.add_subplot()


def frame_indices(record: Record, every: int = 2, times: Sequence[float] | None = None) -> np.ndarray:
    """Indices of the recorded states that become frames.

    Parameters
    ----------
    record : Record
        The run.
    every : int
        Take one recorded state in ``every`` (the states are ``dt`` = 0.1 s apart), >= 1.
    times : sequence of float or None
        Times (s) that must be frames (default: the scenario's snapshot times, Fig. 2 / 4),
        each mapped to its closest recorded state with :meth:`Record.index_at`. The last
        recorded state is always a frame.

    Returns
    -------
    numpy.ndarray
        Sorted, unique indices, shape (F,), int.

    Raises
    ------
    cbf_lab.errors.StateError
        If ``every`` is not an integer >= 1 or a time is not finite.
    """
    every = _check_positive_int("every", every)
    times = list(record.snapshot_times if times is None else times)
    for tq in times:
        if not math.isfinite(float(tq)):
            raise StateError(f"animation: snapshot time must be finite, got {tq!r}")
    last = record.t.size - 1
    ks = set(range(0, last + 1, every)) | {last} | {record.index_at(float(tq)) for tq in times}
    return np.array(sorted(ks), dtype=int)


def frames(
    record: Record,
    every: int = 2,
    *,
    times: Sequence[float] | None = None,
    width: float = 5.0,
    dpi: float = 60.0,
    fig_number: int | None = None,
    show_points: bool = True,
) -> list[Image.Image]:
    """Render the animation's frames.

    Parameters
    ----------
    record : Record
        The run (any outcome; a run that stopped early is drawn up to its last state).
    every : int
        One frame per ``every`` recorded states (see :func:`frame_indices`).
    times : sequence of float or None
        Times that must be frames (default: the paper's snapshot times); their frames say
        "snapshot (a)", "(b)", ... in the title.
    width : float
        Figure width in inches (the height follows the scene's aspect ratio).
    dpi : float
        Resolution; ``width * dpi`` is the frame width in pixels.
    fig_number : int or None
        Figure number for the title; None: the paper's (2 for S1, 4 for S2) when the record is
        the paper's experiment (:func:`cbf_lab.output.plotting.paper_figures`), else the
        scenario's name and no number.
    show_points : bool
        Draw the obstacles' collision points.

    Returns
    -------
    list of PIL.Image.Image
        RGB frames, all the same size, in time order.

    Raises
    ------
    cbf_lab.errors.StateError
        For a bad ``every``, ``width`` or ``dpi`` (not finite, not positive).
    """
    width = _check_positive_float("width", width)
    dpi = _check_positive_float("dpi", dpi)
    times = list(record.snapshot_times if times is None else times)
    ks = frame_indices(record, every, times)
    snap = {record.index_at(float(tq)): "abcdefgh"[j] for j, tq in enumerate(times[:8])}
    numbers = paper_figures(record) if fig_number is None else None
    fig_number = fig_number if numbers is None else numbers[0]
    head = f"Fig. {fig_number} animated" if fig_number is not None else record.scenario
    whose = "paper's snapshot" if fig_number is not None else "snapshot"
    lo, hi = scene_extent(record, pad=1.0)
    fig, canvas, ax = frame_figure(lo, hi, width, dpi)
    out = []
    for k in ks:
        ax.clear()
        draw_scene(ax, record, int(k), show_points=show_points)
        ax.set_xlim(float(lo[0]), float(hi[0]))
        ax.set_ylim(float(lo[1]), float(hi[1]))
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        mark = f"  [{whose} ({snap[int(k)]})]" if int(k) in snap else ""
        ax.set_title(f"{head}: t = {record.t[k]:.1f} s{mark}", fontsize=9)
        canvas.draw()
        out.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy()))
    return out


def encode(record: Record, fmt: str = "png", *, every: int = 2, fps: float = 10.0, **kwargs) -> bytes:
    """The animation as bytes.

    Parameters
    ----------
    record : Record
        The run.
    fmt : {"png", "gif"}
        Animated PNG (APNG) or GIF.
    every : int
        One frame per ``every`` recorded states.
    fps : float
        Frames per second of playback (> 0). With ``every = 2`` and ``fps = 10`` the run
        plays at twice real time (each frame covers 0.2 s of the run and shows for 0.1 s).
    **kwargs
        Passed to :func:`frames` (``times``, ``width``, ``dpi``, ``fig_number``, ``show_points``).

    Returns
    -------
    bytes
        The encoded file; it loops forever.

    Raises
    ------
    cbf_lab.errors.StateError
        For an unknown format or a bad ``every`` / ``fps``.
    """
    if fmt not in FORMATS:
        raise StateError(f"animation: format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    fps = _check_positive_float("fps", fps)
    imgs = frames(record, every, **kwargs)
    buf = io.BytesIO()
    duration = int(round(1000.0 / fps))
    if fmt == "gif":
        imgs = [im.convert("P", palette=Image.Palette.ADAPTIVE, colors=64) for im in imgs]
    imgs[0].save(buf, format=FORMATS[fmt], save_all=True, append_images=imgs[1:], duration=duration, loop=0)
    return buf.getvalue()


def save(record: Record, path: str | Path, *, every: int = 2, fps: float = 10.0, **kwargs) -> Path:
    """Write the animation to ``path`` (``.gif`` or ``.png``), atomically.

    The file is written to a temporary file in the same folder and renamed into place
    (:func:`cbf_lab.files.atomic_write`), so a reader never sees half a file, an error leaves
    the old file (or none), and a folder or symbolic link at ``path`` is refused, not replaced.

    Parameters
    ----------
    record : Record
    path : str or pathlib.Path
        Output file; its suffix picks the format.
    every, fps, **kwargs
        As for :func:`encode`.

    Returns
    -------
    pathlib.Path

    Raises
    ------
    cbf_lab.errors.StateError
        For a suffix other than ``.gif`` / ``.png``, or bad ``every`` / ``fps``.
    cbf_lab.errors.OutputError
        ``path`` is a folder, a symbolic link or another non-regular file.
    """
    path = Path(path)
    fmt = path.suffix.lower().lstrip(".")
    if fmt not in FORMATS:
        raise StateError(f"animation: {path.name}: suffix must be .gif or .png, got {path.suffix!r}")
    data = encode(record, fmt, every=every, fps=fps, **kwargs)
    path.parent.mkdir(parents=True, exist_ok=True)
    return atomic_write(path, lambda fh: fh.write(data))  # refuses a folder or link there (cbf_lab.files)


def show(record: Record, *, every: int = 2, fps: float = 10.0, **kwargs):
    """An animated PNG of the run for a notebook cell (leave it as the cell's last expression).

    Parameters
    ----------
    record : Record
    every, fps, **kwargs
        As for :func:`encode`.

    Returns
    -------
    IPython.display.Image
        Displayed as ``image/png`` (not compared by nbval; browsers play APNG).
    """
    from IPython.display import Image as IPyImage

    return IPyImage(data=encode(record, "png", every=every, fps=fps, **kwargs), format="png")
