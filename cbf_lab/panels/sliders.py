"""The explorers' controls: one slider (or checkbox) per parameter a scenario panel can change.

:data:`SLIDERS` names them in display order; :func:`make_slider` builds one, starting at a
value. Every slider has ``continuous_update=False``, so a run starts when the slider is
released, not on every pixel of the drag.
"""

from __future__ import annotations

from typing import Any

import ipywidgets as widgets

__all__ = ["SLIDERS", "make_slider"]

#: Names :func:`make_slider` knows how to make a control for, in display order: the gains of
#: eqs. (24b)-(24d), the slack weight, M, the obstacles' speed, dh/dt on or off, and the entries of
#: the control weight ``R = diag(R_1, R_2)`` of eq. (24a) (``R_1``: v_x or v, ``R_2``: v_y or omega).
SLIDERS = ("alpha", "gamma_d", "slack_weight", "M", "obstacle_speed_scale", "dh_dt", "gamma_theta", "R_1", "R_2")
_LOG = dict(base=10, readout_format=".3g")  # log sliders: min and max are exponents of 10
_CONTROLS = {  # name -> (widget, its settings)
    "alpha": (widgets.FloatSlider, dict(min=0.1, max=5.0, step=0.1, description="alpha (1/s)")),
    "gamma_d": (widgets.FloatSlider, dict(min=0.1, max=3.0, step=0.05, description="gamma_d (1/s)")),
    "slack_weight": (widgets.FloatLogSlider, dict(min=0, max=5, step=0.25, description="slack weight p", **_LOG)),
    "M": (widgets.IntSlider, dict(min=4, max=64, step=1, description="M (points/obstacle)")),
    "obstacle_speed_scale": (widgets.FloatSlider, dict(min=0.0, max=3.0, step=0.1, description="obstacle speed (x)")),
    "dh_dt": (widgets.Checkbox, dict(description="include dh/dt")),
    "gamma_theta": (widgets.FloatSlider, dict(min=0.1, max=10.0, step=0.1, description="gamma_theta (1/s)")),
    **{f"R_{j}": (widgets.FloatLogSlider, dict(min=-2, max=2, step=0.1, description=f"R entry {j} (weight)", **_LOG))
       for j in (1, 2)},
}


def make_slider(name: str, value: Any) -> widgets.ValueWidget:
    """The control a scenario panel uses for one parameter, starting at ``value``.

    Parameters
    ----------
    name : str
        One of :data:`SLIDERS`.
    value : float, int or bool
        Initial value (for ``slack_weight``, the slack weight p between 1 and 1e5, and for
        ``R_1`` / ``R_2`` a weight between 0.01 and 100, on log sliders).

    Returns
    -------
    ipywidgets.ValueWidget
        A slider (``continuous_update=False``) or, for ``dh_dt``, a checkbox.

    Raises
    ------
    ValueError
        For a name not in :data:`SLIDERS`.
    """
    if name not in _CONTROLS:
        raise ValueError(f"no slider for {name!r}; known: {', '.join(SLIDERS)}")
    kind, settings = _CONTROLS[name]
    common = dict(style={"description_width": "11em"}, layout=widgets.Layout(width="30em"))
    if kind is widgets.Checkbox:
        return kind(value=bool(value), **settings, **common)
    return kind(value=int(value) if kind is widgets.IntSlider else value, continuous_update=False, **settings, **common)
