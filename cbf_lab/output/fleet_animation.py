"""A fleet run animated: every robot's body and trail, the obstacles and the goals, one frame per few states.

The pattern of :mod:`cbf_lab.output.animation` (matplotlib's Agg canvas without pyplot, frames
written with Pillow as an animated PNG or a GIF): :func:`frames`, :func:`encode` and
:func:`show` (an :class:`IPython.display.Image` for a notebook). A robot that collided (the
verdict of :class:`~cbf_lab.fleet.record.FleetRecord`) is drawn red from its first collision on.
"""

from __future__ import annotations

import io

import numpy as np
from matplotlib.patches import Polygon as PolygonPatch
from PIL import Image

from cbf_lab.errors import StateError
from cbf_lab.fleet.bodies import place
from cbf_lab.fleet.record import FleetRecord
from cbf_lab.output.animation import FORMATS, frame_figure

__all__ = ["frames", "encode", "show", "draw_fleet"]


def _extent(rec: FleetRecord, pad: float = 1.5) -> tuple[np.ndarray, np.ndarray]:
    pts = [rec.poses[..., :2].reshape(-1, 2), rec.goals]
    lo = np.min([p.min(axis=0) for p in pts], axis=0) - pad
    hi = np.max([p.max(axis=0) for p in pts], axis=0) + pad
    return lo, hi


def draw_fleet(ax, rec: FleetRecord, k: int, trail: int = 60) -> None:
    """Draw state k of a fleet run on a matplotlib axes: obstacles, goals, trails and bodies."""
    for o in range(len(rec.obstacle_names)):
        outline = rec.obstacle_outline[o, :rec.n_outline[o]] + rec.obstacle_position[k, o]
        ax.add_patch(PolygonPatch(outline, closed=True, facecolor="0.75", edgecolor="0.4", lw=0.8))
    ax.plot(rec.goals[:, 0], rec.goals[:, 1], "x", color="0.3", ms=4)
    first = rec.first_collision
    k0 = max(0, k - trail)
    bodies = place(rec.vertices, rec.poses[k])
    colors = ["tab:blue" if rec.dynamics[r] == "single_integrator" else "tab:green" for r in range(rec.n)]
    for r in range(rec.n):
        hit = 0 <= first[r] <= k
        ax.plot(rec.poses[k0:k + 1, r, 0], rec.poses[k0:k + 1, r, 1], "-", color=colors[r], lw=0.6, alpha=0.5)
        ax.add_patch(PolygonPatch(bodies[r, :rec.n_vertices[r]], closed=True, alpha=0.8, lw=0.6,
                                  facecolor="tab:red" if hit else colors[r], edgecolor="k"))


def frames(rec: FleetRecord, every: int = 5, width: float = 5.0, dpi: float = 60.0) -> list[Image.Image]:
    """RGB frames of the run, one per ``every`` recorded states (the last state always included)."""
    if isinstance(every, bool) or not isinstance(every, int) or every < 1:
        raise StateError(f"fleet animation: every must be an integer >= 1, got {every!r}")
    ks = list(range(0, len(rec.t), every))
    if ks[-1] != len(rec.t) - 1:
        ks.append(len(rec.t) - 1)
    lo, hi = _extent(rec)
    fig, canvas, ax = frame_figure(lo, hi, width, dpi)
    out = []
    for k in ks:
        ax.clear()
        draw_fleet(ax, rec, k)
        ax.set_xlim(float(lo[0]), float(hi[0]))
        ax.set_ylim(float(lo[1]), float(hi[1]))
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title(f"{rec.scene} ({rec.mode}, {rec.n} robots): t = {rec.t[k]:.1f} s", fontsize=9)
        canvas.draw()
        out.append(Image.fromarray(np.asarray(canvas.buffer_rgba())[..., :3].copy()))
    return out


def encode(rec: FleetRecord, fmt: str = "gif", *, every: int = 5, fps: float = 10.0, **kwargs) -> bytes:
    """The animation as bytes: ``"gif"`` or ``"png"`` (animated PNG); it loops forever."""
    if fmt not in FORMATS:
        raise StateError(f"fleet animation: format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if not (isinstance(fps, (int, float)) and not isinstance(fps, bool) and 0 < fps < float("inf")):
        raise StateError(f"fleet animation: fps must be a finite number > 0, got {fps!r}")
    imgs = frames(rec, every, **kwargs)
    if fmt == "gif":
        imgs = [im.convert("P", palette=Image.Palette.ADAPTIVE, colors=64) for im in imgs]
    buf = io.BytesIO()
    imgs[0].save(buf, format=FORMATS[fmt], save_all=True, append_images=imgs[1:], duration=int(round(1000 / fps)),
                 loop=0)
    return buf.getvalue()


def show(rec: FleetRecord, *, every: int = 5, fps: float = 10.0, **kwargs):
    """The animation as an animated PNG for a notebook cell (:class:`IPython.display.Image`)."""
    from IPython.display import Image as IPImage

    return IPImage(data=encode(rec, "png", every=every, fps=fps, **kwargs), format="png")
