"""The checkers of the course's exercises, one module per notebook (importing this registers them).

Each checker takes the student's function (or answer), runs it on random cases with the
library's own implementation hidden (:func:`cbf_lab.course.exercises.hidden`), compares it
with the library to 1e-9 and returns a pass message, or raises
:class:`~cbf_lab.course.exercises.Wrong` with a hint for the usual mistake it recognises.
"""

from cbf_lab.course.checks import nb01, nb02, nb03, nb04, nb05, nb06, nb09, nb11  # noqa: F401
