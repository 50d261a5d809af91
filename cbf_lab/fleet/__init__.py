"""Beyond the paper: a fleet of whole-body robots, each with its own time-varying CLF-CBF-QP.

The paper ends with "extending our proposed approach to multi-robot systems will be explored in
future research". Here every robot (any simple polygon or union of rectangles; single integrator
or unicycle) solves its own QP every step and sees every other robot within its sensing radius
as a moving obstacle: the paper's dynamic-obstacle case twice over, since each robot's dh/dt is
another robot's control. The modes (:mod:`cbf_lab.fleet.modes`) choose the rows (sampled, exact,
disc) and how a pairwise row is shared (reciprocal, non-cooperative, centralized), and say what
each guarantees. The one collision verdict (:mod:`cbf_lab.verdict`) judges every robot pair and
robot-obstacle pair on the exact clearance of the real bodies.

- :func:`load_fleet` reads a scene (``data/fleet/*.toml``; format in :mod:`cbf_lab.fleet.scene`);
- :func:`simulate_fleet` runs it and returns a :class:`FleetRecord` (``save``/``load`` to ``.npz``);
- :mod:`cbf_lab.fleet.generators`: seeded swaps, doorways and random fleets.
"""

from cbf_lab.fleet.modes import DEFAULT_MODE, MODES
from cbf_lab.fleet.record import FleetRecord
from cbf_lab.fleet.scene import Fleet, FleetRobot, load_fleet
from cbf_lab.fleet.simulate import SENSING_RADIUS, simulate_fleet

__all__ = ["load_fleet", "simulate_fleet", "FleetRecord", "Fleet", "FleetRobot", "MODES", "DEFAULT_MODE",
           "SENSING_RADIUS"]
