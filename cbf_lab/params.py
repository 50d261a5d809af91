"""Controller and simulation parameters (Table I and the choices the paper leaves open).

Two named sets ship in ``data/params/``: ``paper`` (Table I, the default) and ``authors``
(the authors' public configuration). A set has a ``[common]`` table and optional
``[single_integrator]`` / ``[unicycle]`` tables whose keys override it for that model.
Every key must be one of the fields of :class:`Params` (except ``name`` and ``dynamics``, which
the file's top-level ``name`` and the table read set); a missing, unknown (with a
did-you-mean), mistyped, NaN or infinite value raises :class:`~cbf_lab.errors.ScenarioError`
naming the file, the key and the value. Files are read with :class:`cbf_lab.config.Table`,
and the same checks of :mod:`cbf_lab.config` run in :meth:`Params.__post_init__`.

To change one value in code: ``dataclasses.replace(params, alpha=2.0)`` (checked alike). The
copy keeps ``name`` ("paper"); :attr:`Params.changed` (``{"alpha": 2.0}``) and
:attr:`Params.label` (``"paper (alpha=2.0)"``) say what differs from the shipped set of that name.
"""

from __future__ import annotations

import dataclasses
import functools
import re
from dataclasses import dataclass, fields
from functools import partial
from pathlib import Path
from typing import Any, Callable, Mapping

from cbf_lab.config import (
    BACKUPS, BODY_MODELS, CBF_METHODS, DYNAMICS, ESCAPES, INTEGRATORS, MAX_ROWS_PER_STEP, MAX_STEPS, SAMPLING,
    SCALE_OPT_SHAPES, Table, check_boolean,
    check_choice, check_finite_float, check_integer, check_string, check_vector, read_toml_file,
)
from cbf_lab.errors import ScenarioError

#: The data the package ships (parameter sets, scenarios, the paper's reference numbers, the
#: study's seeds and saved results): the folder beside this module, so it works from a wheel,
#: a non-editable install or the source tree alike (the package is always installed as files,
#: never zipped; ``importlib.resources.files`` gives this same folder but costs ~8 ms of
#: imports at start-up). The repository's top-level ``data/`` is a link to this folder.
DATA_DIR = Path(__file__).parent / "data"
PARAMS_DIR = DATA_DIR / "params"
SCENARIOS_DIR = DATA_DIR / "scenarios"
MODELS = DYNAMICS


@dataclass(frozen=True)
class Params:
    """Every number and switch of the controller and the simulation, for one robot model.

    Attributes
    ----------
    alpha : float
        Class-K gain of every CBF, alpha(h) = alpha h, 1/s (Table I: 1.0).
    gamma_d : float
        Class-K gain of V_d, 1/s (Table I: 1.0).
    gamma_theta : float
        Class-K gain of V_theta, 1/s (Table I: 3.0).
    slack_weight : float
        Diagonal of the slack weight H (Table I's p: 1000).
    M : int
        Collision points per obstacle (Table I: 24).
    sampling : {"arc_length", "per_edge"}
        How the M points are placed on an obstacle's boundary: evenly by arc length (our
        reading of the paper) or M / edges per edge, corners once (the authors').
    exact_circles : bool
        Circles as one row, h = RC-ESDF(centre) - radius (the authors'), instead of sampled.
    cbf : {"sampled", "exact", "scale_opt"}
        The paper's sampled collision points, the exact whole-body CBF, or the
        scale-optimisation baseline (:mod:`cbf_lab.barriers.scale_opt`; h = beta - beta_min,
        dimensionless).
    margin : float
        Safety margin subtracted from every h, metres.
    rows_per_obstacle : int
        Keep only this many rows per obstacle, those with the smallest h (0: all).
    drop_degenerate_heading_row : bool
        Skip (24c) in a step where L_g V_theta is exactly 0 (the authors').
    dh_dt : bool
        Include the time-varying term dh/dt of eq. (17) (False only to show why it matters).
    body_model : {"union", "polygon"}
        The robot's RC-ESDF: the union of its rectangle parts (the paper) or its exact polygon.
    dt : float
        Time step, s (0.1).
    t_max : float
        Horizon, s (20).
    integrator : {"euler", "rk4"}
        Integration of the robot's motion over a step (see :mod:`cbf_lab.dynamics`).
    solver : str
        qpsolvers backend.
    u_max : tuple of float
        Symmetric input bounds (m/s; rad/s for omega).
    R : tuple of float
        Diagonal of the control weight R in 1/2 u^T R u.
    arrival_tolerance : float
        The robot has arrived when its reference point is this close to the goal, metres.
    heading_clf : bool
        Include the heading CLF (24c) for a robot with a heading (optional, default true;
        false shows why V_d alone cannot steer the unicycle).
    discrete_guard : float
        Extra margin of the exact CBF against what one Euler step can lose, metres
        (optional, default 0; see :class:`cbf_lab.barriers.exact_cbf.ExactCBF`).
    spacing : float
        Sampled CBF only: when > 0, sample each obstacle by spacing instead of a fixed
        count, ``M_i = max(3, ceil(perimeter_i / spacing))`` points on obstacle i (circles
        too), metres (optional, default 0: every obstacle gets ``M`` points).
    escape : {"none", "tangent", "perturb", "planner"}
        Deadlock escape (:mod:`cbf_lab.liveness`): which goal the CLF rows see after a detected
        deadlock; no escape changes a CBF row (optional, default "none": the paper's).
    backup : {"none", "brake_turn"}
        What a step whose QP is infeasible does (:mod:`cbf_lab.backup`): "none" ends the run
        "infeasible" (the paper's; the default of both shipped sets, so ``reproduce`` is
        unchanged); "brake_turn" applies the first step of a backup policy (brake, turn on the
        spot, drive at full input) whose rollout the exact clearance verifies, recorded per step
        in ``Record.backup``. No CBF row is ever relaxed (optional, default "none").
    scale_opt_shape : {"naive", "hull", "parts"}
        Scale-optimisation baseline only: the L's edge half-planes as if it were convex
        ("naive"), its convex hull ("hull") or its convex parts, one row per part and obstacle
        ("parts"; optional, default).
    beta_min : float
        Scale-optimisation baseline only: the safe set is beta >= beta_min (> 1); 0 (optional,
        default): the authors' value, 1.2 for the single integrator, 1.5 for the unicycle.
    scale_opt_band : float
        Scale-optimisation baseline only: besides the active pieces, every piece whose beta is
        within this band of the minimum gets its own row (dimensionless, >= 0; optional,
        default 0.02; 0: the active pieces only, which chatters between two pieces and lets
        the hull collide on S2: ``benchmarks/results/scale_opt_claim.md``).
    dynamics : {"single_integrator", "unicycle"} or None
        The robot model the set was read for (:func:`load_params` sets it);
        :func:`cbf_lab.simulation.simulate` refuses a set made for the other robot. None: a set
        built in code, usable with either.
    name : str
        Name of the parameter set.

    Every value is checked on construction, so ``dataclasses.replace`` is checked too: floats
    must be finite (NaN and +-inf are refused), integers are integers (not 24.9, not True),
    booleans are booleans (not "no", not 0), choices are one of the lists of
    :mod:`cbf_lab.config`, and the horizon has at most :data:`~cbf_lab.config.MAX_STEPS` steps.
    """

    alpha: float
    gamma_d: float
    gamma_theta: float
    slack_weight: float
    M: int
    sampling: str
    exact_circles: bool
    cbf: str
    margin: float
    rows_per_obstacle: int
    drop_degenerate_heading_row: bool
    dh_dt: bool
    body_model: str
    dt: float
    t_max: float
    integrator: str
    solver: str
    u_max: tuple[float, ...]
    R: tuple[float, ...]
    arrival_tolerance: float
    discrete_guard: float = 0.0
    heading_clf: bool = True
    spacing: float = 0.0
    escape: str = "none"
    backup: str = "none"
    scale_opt_shape: str = "parts"
    beta_min: float = 0.0
    scale_opt_band: float = 0.02
    dynamics: str | None = None
    name: str = "custom"

    def __post_init__(self) -> None:
        self.validate("<Params>")

    def validate(self, file: str, keys: Mapping[str, str] | None = None) -> None:
        """Check and normalise every value (ints to float where a float is meant, lists to tuples).

        Parameters
        ----------
        file : str
            Named in the message ("<Params>" for values given in code).
        keys : mapping or None
            Dotted key of each field in ``file`` (e.g. ``"common.alpha"``); the field name otherwise.

        Raises
        ------
        ScenarioError
            Naming the key and the value: a wrong type (``True`` for a number, ``24.9`` for an
            integer, ``"no"`` for a boolean), NaN or +-inf, an impossible value, or a horizon of
            more than :data:`~cbf_lab.config.MAX_STEPS` steps.
        """
        keys = keys or {}
        for name, check in _CHECKS.items():
            object.__setattr__(self, name, check(getattr(self, name), file, keys.get(name, name)))
        steps = self.t_max / self.dt
        where = f"{keys.get('t_max', 't_max')} / {keys.get('dt', 'dt')}"
        if round(steps) < 1:
            raise ScenarioError(file, where, steps, f"t_max = {self.t_max!r} s is shorter than one step dt = {self.dt!r} s")
        if steps > MAX_STEPS:
            raise ScenarioError(file, where, steps,
                                f"t_max = {self.t_max!r} s at dt = {self.dt!r} s is {steps:.3g} steps, over the limit "
                                f"of {MAX_STEPS} (MAX_STEPS in cbf_lab/config.py); use a larger dt or a smaller t_max")

    @property
    def n_steps(self) -> int:
        """Number of control steps in the horizon, round(t_max / dt)."""
        return int(round(self.t_max / self.dt))

    def to_dict(self) -> dict[str, Any]:
        """Plain-dict copy (for JSON reports and .npz metadata)."""
        return dataclasses.asdict(self)

    # ------------------------------------------------------------ what was changed
    @property
    def named_set(self) -> Params | None:
        """The shipped parameter set this one is named after, or None.

        The set of ``data/params/<name>.toml`` (``"paper"``, ``"authors"``) for this set's
        robot model. A set without a model (``dynamics = None``: built in code, or the run of a
        user's model) is compared with the variant of the named set it differs from least (ties:
        the first of :data:`~cbf_lab.config.DYNAMICS`). None when ``name`` names no shipped set
        (a name of your own, ``"custom"``, or one that says what changed, ``"paper + M8"``).
        """
        if not _SET_NAME.fullmatch(self.name) or not (PARAMS_DIR / f"{self.name}.toml").is_file():
            return None
        if self.dynamics is not None:
            return _shipped(self.name, self.dynamics)
        variants = [_shipped(self.name, model) for model in MODELS]
        return min(variants, key=lambda base: len(_differences(self, base)))  # min keeps the first of a tie

    @property
    def changed(self) -> dict[str, Any]:
        """The values that differ from the named set (:attr:`named_set`), in field order.

        E.g. ``{"M": 4}`` for ``dataclasses.replace(load_params("paper", model), M=4)``; ``{}``
        for the set as shipped, and for a set that names no shipped set. ``name`` and
        ``dynamics`` are not parameters of the method and never count.
        """
        base = self.named_set
        return {} if base is None else _differences(self, base)

    @property
    def label(self) -> str:
        """The set's name, with what was changed from the named set: ``"paper (M=4, alpha=2.0)"``.

        ``name`` alone when nothing was changed or the name is not a shipped set's (it then says
        itself what it is). Unlike ``name``, which ``dataclasses.replace`` keeps, the label
        follows every change, so two runs with different parameters never share a label when
        they share a named set. Floats are written exactly (Python's shortest repr).
        """
        changed = self.changed
        if not changed:
            return self.name
        return f"{self.name} ({', '.join(f'{k}={_text(v)}' for k, v in changed.items())})"


#: A name that can be a shipped set's file name (no path, no suffix).
_SET_NAME = re.compile(r"[A-Za-z0-9_-]+")
#: Fields that describe a set rather than set a value of the method.
_NOT_COMPARED = ("name", "dynamics")


@functools.lru_cache(maxsize=16)
def _shipped(name: str, model: str) -> Params:
    """A shipped set, read once per process (the package's own data files)."""
    return load_params(name, model)


def _differences(params: Params, base: Params) -> dict[str, Any]:
    """``params``' values that differ from ``base``'s, in field order (``name`` and ``dynamics`` aside)."""
    return {k: getattr(params, k) for k in _FIELDS if k not in _NOT_COMPARED and getattr(params, k) != getattr(base, k)}


def _text(value: Any) -> str:
    """A parameter value in a label: exact floats, ``(2.0, 1.0)`` for a pair, bare strings."""
    if isinstance(value, tuple):
        return f"({', '.join(_text(v) for v in value)})"
    return repr(value) if isinstance(value, float) else str(value)


def _pair(unit: str) -> Callable[[Any, str, str], tuple[float, ...]]:
    return lambda v, f, k: tuple(check_vector(v, f, k, 2, positive=True, unit=unit, max_abs=None).tolist())


def _beta_min(value: Any, file: str, key: str) -> float:
    x = check_finite_float(value, file, key, min=0.0)
    if 0.0 < x <= 1.0:
        raise ScenarioError(file, key, value, "must be 0 (the authors' value per robot) or a finite number > 1 "
                            "(beta <= 1 is contact)")
    return x


def _optional_dynamics(value: Any, file: str, key: str) -> str | None:
    return None if value is None else check_choice(value, file, key, DYNAMICS)


#: The check of every field, in the order of the fields (one vocabulary with the TOML reader).
_CHECKS: dict[str, Callable[[Any, str, str], Any]] = {
    "alpha": partial(check_finite_float, positive=True, unit="1/s"),
    "gamma_d": partial(check_finite_float, positive=True, unit="1/s"),
    "gamma_theta": partial(check_finite_float, positive=True, unit="1/s"),
    "slack_weight": partial(check_finite_float, positive=True),
    "M": partial(check_integer, min=3, max=MAX_ROWS_PER_STEP),
    "sampling": partial(check_choice, choices=SAMPLING),
    "exact_circles": check_boolean,
    "cbf": partial(check_choice, choices=CBF_METHODS),
    "margin": partial(check_finite_float, min=0.0, unit="metres"),
    "rows_per_obstacle": partial(check_integer, min=0, max=MAX_ROWS_PER_STEP),
    "drop_degenerate_heading_row": check_boolean,
    "dh_dt": check_boolean,
    "body_model": partial(check_choice, choices=BODY_MODELS),
    "dt": partial(check_finite_float, positive=True, unit="s"),
    "t_max": partial(check_finite_float, positive=True, unit="s"),
    "integrator": partial(check_choice, choices=INTEGRATORS),
    "solver": check_string,
    "u_max": _pair("m/s; rad/s for omega"),
    "R": _pair(""),
    "arrival_tolerance": partial(check_finite_float, positive=True, unit="metres"),
    "discrete_guard": partial(check_finite_float, min=0.0, unit="metres"),
    "heading_clf": check_boolean,
    "spacing": partial(check_finite_float, min=0.0, unit="metres; 0: use M points per obstacle"),
    "escape": partial(check_choice, choices=ESCAPES),
    "backup": partial(check_choice, choices=BACKUPS),
    "scale_opt_shape": partial(check_choice, choices=SCALE_OPT_SHAPES),
    "beta_min": _beta_min,
    "scale_opt_band": partial(check_finite_float, min=0.0),
    "dynamics": _optional_dynamics,
    "name": partial(check_string, nonempty=False),
}

_FIELDS = {f.name: f for f in fields(Params)}
#: Fields a parameter file may set ("name" is the file's top-level name; "dynamics" is the table read).
_FILE_KEYS = tuple(k for k in _FIELDS if k not in ("name", "dynamics"))


def params_from_mapping(data: Mapping[str, Any], model: str, file: str = "<dict>") -> Params:
    """Build the :class:`Params` of one robot model from a parsed parameter file.

    Parameters
    ----------
    data : mapping
        Parsed TOML: ``name``, ``description``, ``[common]`` and optional per-model tables.
    model : {"single_integrator", "unicycle"}
        Which robot the set is for; the result's ``dynamics`` is set to it, and
        :func:`cbf_lab.simulation.simulate` refuses it for a scenario of the other robot.
    file : str
        Name used in error messages.

    Returns
    -------
    Params

    Raises
    ------
    ScenarioError
        Missing, unknown or mistyped key, or an impossible value.
    """
    check_choice(model, file, "dynamics", MODELS)
    top = Table(data, file)
    top.allow({"name", "description", "common", *MODELS})
    merged: dict[str, Any] = {}
    keys: dict[str, str] = {}
    for table_name in ("common", model):
        section = top.table(table_name) if table_name in top else Table({}, file, table_name)
        section.allow(_FILE_KEYS, {"name": "the set's name is the top-level key 'name', not a parameter",
                                   "dynamics": "set by the table: put model-specific values in "
                                               "[single_integrator] or [unicycle]"})
        for key in section.data:
            merged[key] = section.read(key, _CHECKS[key])
            keys[key] = section.where(key)
    missing = [k for k in _FILE_KEYS if _FIELDS[k].default is dataclasses.MISSING and k not in merged]
    if missing:
        raise ScenarioError(file, f"{model}.{missing[0]}" if len(missing) == 1 else f"[{', '.join(missing)}]",
                            None, f"missing; set it in [common] or [{model}]")
    name = top.string("name", Path(file).stem, nonempty=False)
    top.string("description", "", nonempty=False)  # free text, but text
    params = Params.__new__(Params)
    defaults = {k: f.default for k, f in _FIELDS.items() if f.default is not dataclasses.MISSING}
    for key, value in {**defaults, **merged, "name": name, "dynamics": model}.items():
        object.__setattr__(params, key, value)
    params.validate(file, keys)
    return params


def read_toml(name_or_path: str | Path, folder: Path, what: str) -> tuple[Path, dict[str, Any]]:
    """Find and parse a TOML file given by name (a file in ``folder``) or by path.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        A name without ``.toml`` (looked up in ``folder``) or a path to a ``.toml`` file.
    folder : pathlib.Path
        Where names are looked up.
    what : str
        What the file is ("parameter set", "scenario"), for error messages.

    Returns
    -------
    path : pathlib.Path
    data : dict
        The parsed file.

    Raises
    ------
    ScenarioError
        Unknown name (the message lists the known ones), missing file, or a file refused by
        :func:`cbf_lab.config.read_toml_file` (not a regular file, over its size, depth or
        string limits, not UTF-8, or invalid TOML).
    """
    key = what.replace(" ", "_")
    path = Path(name_or_path)
    if path.suffix != ".toml":
        if path.suffix and path.exists():
            raise ScenarioError(str(path), key, str(path), f"not a .toml file (suffix {path.suffix!r}; "
                                "the suffix must be exactly '.toml'); rename it, or give a name of a known one")
        path = folder / f"{name_or_path}.toml"
        if not path.exists():
            known = sorted(p.stem for p in folder.glob("*.toml"))
            raise ScenarioError(str(name_or_path), key, str(name_or_path),
                                f"no such {what}; known: {', '.join(known)}, or give a .toml path")
    if not path.exists():
        raise ScenarioError(str(path), key, str(path), "file not found")
    return path, read_toml_file(path, key)


def load_params(name_or_path: str | Path, model: str) -> Params:
    """Load a parameter set by name (``"paper"``, ``"authors"``) or from a TOML path.

    Parameters
    ----------
    name_or_path : str or pathlib.Path
        A name of a file in ``data/params/`` (without ``.toml``) or a path.
    model : {"single_integrator", "unicycle"}
        The robot model whose values are wanted.

    Returns
    -------
    Params
    """
    path, data = read_toml(name_or_path, PARAMS_DIR, "parameter set")
    return params_from_mapping(data, model, str(path))
