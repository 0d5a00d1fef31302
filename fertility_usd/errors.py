"""The one exception hierarchy of fertility-usd.

Every error a user can cause derives from :class:`FertilityError`. The CLI turns these into
one line on stderr and exit code 2; anything else is an internal error (exit 1) and keeps
its traceback, because then the bug is ours.

Messages name the rule that was broken, the value found and where (prim path, guide index,
face id), e.g. ``"/Char/Skin: face 12 uses point index 9001, but the mesh has 500 points"``.
"""

from __future__ import annotations


class FertilityError(Exception):
    """Base class of every error fertility-usd raises on purpose."""

    exit_code = 2


class InputError(FertilityError):
    """The input asset breaks a rule (bad mesh, no usable guide, unreadable file...)."""


class UsageError(FertilityError):
    """The request itself is wrong (bad flag value, unknown operator or parameter...)."""


class OutputError(FertilityError):
    """The output cannot be written where asked (missing folder, read-only, equals input)."""


class ValidationError(FertilityError):
    """A layer we wrote or were asked to check fails a validator."""


class MemoryBudgetError(FertilityError):
    """A run would not fit in memory: its plan is over the budget (refused before the work), or
    an allocation failed anyway (the stage is named). ``plan``: the ``plan.RunPlan``, if any."""

    def __init__(self, message: str, plan=None):
        super().__init__(message)
        self.plan = plan
