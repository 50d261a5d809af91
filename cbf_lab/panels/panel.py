"""The one panel mechanism: controls, an Output widget, a plain view function.

Every explorer of the series (notebooks 01, 02, 03, 05, 06, 08, 09, 10, 11), and one a
researcher builds for their own scenario (:func:`cbf_lab.panels.scenario.scenario_panel`), is a
:class:`Panel`:

- a **view**, a plain function of the controls' values that returns a
  :class:`matplotlib.figure.Figure`, or a tuple whose last item is the Figure and whose
  other items are the data it drew (a run, the QP's numbers, ...). It draws nothing on
  screen and can be called and tested without a browser;
- **controls**, ipywidgets value widgets by keyword of the view (sliders with
  ``continuous_update=False``, so the view runs when a slider is released, not on every
  pixel of a drag);
- an :class:`ipywidgets.Output` that shows the figure.

The panel calls the view once when it is built and again on every change of a control's
value, renders the figure to PNG (:func:`figure_output`) and puts it into the Output
widget's ``outputs``. That list is widget state, which the kernel sends to the browser, so
the figure is there when the cell's output appears and is replaced on every release, in
JupyterLab and in the classic notebook, whatever the matplotlib backend. Returning a
Figure from an :func:`ipywidgets.interactive` callback does not do this: ``interactive``
does not display the value its function returns, and pyplot does not manage a
``Figure()`` built without it, so a browser showed only the sliders.

Because the image is state of the Output widget, a test without a kernel sees what a
browser would show: ``panel.output.outputs[0]["data"]["image/png"]``.
"""

from __future__ import annotations

import base64
import io
import traceback
from collections.abc import Callable, Mapping
from typing import Any

import ipywidgets as widgets
from matplotlib.figure import Figure

__all__ = ["Panel", "error_output", "figure_of", "figure_output"]


def figure_of(result: Any) -> Figure:
    """The Figure in what a panel's view returned.

    Parameters
    ----------
    result : Figure or tuple
        A Figure, or a tuple (e.g. a :class:`typing.NamedTuple`) whose last item is one.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    TypeError
        If ``result`` is neither.
    """
    if isinstance(result, Figure):
        return result
    if isinstance(result, tuple) and result and isinstance(result[-1], Figure):
        return result[-1]
    raise TypeError(f"a panel's view must return a Figure or a tuple ending in one, got {type(result).__name__}")


def figure_output(fig: Figure) -> dict[str, Any]:
    """A figure as one notebook output (nbformat ``display_data``): a PNG and its text repr.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        Rendered at its own dpi, cropped to its artists (``bbox_inches="tight"``, as the
        inline backend does).

    Returns
    -------
    dict
        ``{"output_type": "display_data", "data": {"image/png": <base64 str>,
        "text/plain": "<Figure size WxH with N Axes>"}, "metadata": {}}``.
    """
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", bbox_inches="tight")
    png = base64.b64encode(buffer.getvalue()).decode("ascii")
    width, height = fig.get_size_inches() * fig.dpi
    text = f"<Figure size {width:g}x{height:g} with {len(fig.axes)} Axes>"
    return {"output_type": "display_data", "data": {"image/png": png, "text/plain": text}, "metadata": {}}


def error_output(error: BaseException) -> dict[str, Any]:
    """An exception as one notebook output (nbformat ``error``), shown where the figure was.

    Parameters
    ----------
    error : BaseException
        The exception a view raised (its traceback, if any, is formatted).

    Returns
    -------
    dict
        ``{"output_type": "error", "ename", "evalue", "traceback": [str, ...]}``.
    """
    lines = traceback.format_exception(type(error), error, error.__traceback__)
    return {"output_type": "error", "ename": type(error).__name__, "evalue": str(error),
            "traceback": [line.rstrip("\n") for line in lines]}


class Panel(widgets.VBox):
    """Controls above an Output widget that shows the figure of their current values.

    Parameters
    ----------
    view : callable
        Called as ``view(**values)`` with one keyword per control; returns a Figure or a
        tuple whose last item is one (see :func:`figure_of`). Bind fixed arguments with
        :func:`functools.partial`.
    controls : mapping of str to ipywidgets.ValueWidget
        The controls by keyword of ``view``, in display order.
    **kwargs
        Passed to :class:`ipywidgets.VBox`.

    Attributes
    ----------
    view : callable
    controls : dict of str to ipywidgets.ValueWidget
        Set a control's ``.value`` to redraw (in a browser: release a slider).
    output : ipywidgets.Output
        Holds one output: the current figure as PNG (:func:`figure_output`) or, when the
        view raised, the traceback (:func:`error_output`).
    result : object
        What the view returned for the current values (None before the first draw).
    figure : matplotlib.figure.Figure or None
        The current figure.
    runs : int
        How many figures the panel has drawn.

    Raises
    ------
    TypeError
        If the view returns something else than a Figure or a tuple ending in one.
    Exception
        Whatever the view raises, on the first draw and on a change (the traceback is also
        put into ``output``, where a browser shows it).
    """

    def __init__(self, view: Callable[..., Any], controls: Mapping[str, widgets.ValueWidget],
                 **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.view = view
        self.controls = dict(controls)
        self.output = widgets.Output()
        self.result: Any = None
        self.figure: Figure | None = None
        self.runs = 0
        self.children = (widgets.VBox(list(self.controls.values())), self.output)
        for control in self.controls.values():
            control.observe(self._on_change, names="value")
        self.redraw()

    def values(self) -> dict[str, Any]:
        """The controls' current values by keyword of the view.

        Returns
        -------
        dict of str to object
            ``{keyword: control.value}``, in display order.
        """
        return {name: control.value for name, control in self.controls.items()}

    def redraw(self) -> None:
        """Run the view on the current values and show its figure (or its error) in ``output``.

        Raises
        ------
        TypeError
            If the view returns something else than a Figure or a tuple ending in one.
        Exception
            Whatever the view raises (its traceback is put into ``output`` first).
        """
        try:
            result = self.view(**self.values())
            fig = figure_of(result)
            shown = figure_output(fig)
        except Exception as error:
            self.output.outputs = (error_output(error),)
            raise
        self.result, self.figure = result, fig
        self.runs += 1
        self.output.outputs = (shown,)

    def _on_change(self, change: Mapping[str, Any]) -> None:
        self.redraw()
