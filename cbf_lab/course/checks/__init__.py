"""The checkers of the course's exercises, one module per notebook (importing this registers them).

An implement-it checker checks one random case, ``f(student, rng, i)``, and registers with
``cases=`` and ``passed=`` (:func:`cbf_lab.course.exercises.exercise` runs the cases); it compares
the student's outputs with the library's to 1e-9 (:func:`cbf_lab.course.exercises.outputs`) and raises
:class:`~cbf_lab.course.exercises.Wrong` with a hint for the usual mistake it recognises.
"""

from cbf_lab.course.checks import nb01, nb02, nb03, nb04, nb05, nb06, nb09, nb11  # noqa: F401
