"""The course's hidden tests: what decides a grade (read by ``python -m cbf_lab course grade``).

This folder sits at the repository root, outside the ``cbf_lab`` package: it is not in the wheel,
not in the student edition, and never bound into a student's sandbox. The grader imports it in
its own process only.

What is hidden here:

* the multiple-choice keys and their hints (the package's public self-check of a choice only
  checks that it is one letter of the options);
* the points and time caps of each exercise, and the allow-list of library helpers a graded
  function may use (the static look flags every other library object the exercise hides);
* the cases: the grader runs the public checkers with a seed drawn fresh for every run
  (:func:`cbf_lab.course.exercises.secret_cases`), in its own process, calling the student's
  function in the student's kernel; the expected values never enter that kernel.
"""

from __future__ import annotations

from typing import Any

from cbf_lab.course.exercises import choice

#: Points per exercise (1 unless listed).
POINTS: dict[str, float] = {"05.2": 2.0}

#: Time cap of one exercise, all its calls together, seconds (the grader's default unless listed).
TIME_CAPS: dict[str, float] = {"05.2": 60.0}

#: Library names a graded function may use although the exercise hides them (none so far: the
#: hide lists name only what implements the exercise).
ALLOW: dict[str, tuple[str, ...]] = {}

#: Multiple choice: exercise id -> (key, options, hint per wrong letter).
CHOICES: dict[str, tuple[str, str, dict[str, str]]] = {
    "02.4": ("b", "abc", {
        "a": "not everywhere: inside the L, a point's depth in one rectangle ignores the other one",
        "c": "the other way round: inside, min(h_1, h_2) is closer to zero than the true depth",
    }),
    "06.3": ("b", "abc", {
        "a": "L_g V_d has no omega entry, so no CLF row asks for a turn: the cheapest omega is chosen",
        "c": "L_g V_d has no omega entry, so no CLF row asks for a turn: the cheapest omega is chosen",
    }),
    "11.3": ("b", "abc", {
        "a": "the half assumes robot j enforces the other half; a robot that keeps its velocity does not, so "
             "half of its approach is not covered",
        "c": "not the reciprocal half: it assumes robot j enforces the other half, and this robot j does not",
    }),
}


def question(exercise_id: str) -> Any:
    """The hidden judge of a question, ``judge(value) -> pass message`` (raises Wrong), or None.

    None means: the public checker decides (a number the student computes by hand, which the
    library gives anyway).
    """
    if exercise_id in CHOICES:
        key, options, hints = CHOICES[exercise_id]
        return lambda answer: choice(answer, key, options, hints)
    return None
