"""Status codes of results (integer arrays, so they live inside compiled, vmapped code).

``PhaseStatus`` is the per-point status of an asymptotic phase (see ``docs/conventions.md``):

====  ===============  ==========================================================================
code  name             meaning
====  ===============  ==========================================================================
0     CONVERGED        the phase is right to ``error`` (tail + integration error, amplification
                       by repelling sets included); ``phase`` is valid
1     MAX_TIME         still converging after ``max_periods`` periods; ``phase`` is NaN
2     DIVERGED         the trajectory left the ball of radius ``escape_radius``; ``phase`` is NaN
3     INVALID_INPUT    the initial condition was NaN or inf; ``phase`` is NaN
4     EQUILIBRIUM      the trajectory sits on an equilibrium (a phaseless point); ``phase`` is NaN
5     SOLVER_FAILED    the integrator failed (e.g. ``max_steps``); ``phase`` is NaN
6     OTHER_ATTRACTOR  the trajectory settles on another attractor (a stable equilibrium, or
                       another cycle: it stays far from this one, moving); ``phase`` is NaN
7     ILL_CONDITIONED  the estimate converged, but a repelling set amplified the integration
                       error 1e3 times beyond a cycle trajectory's and above ``phase_tol`` (also
                       after a second solve at 1e-3 times the tolerances); ``phase`` is the best
                       estimate and ``error`` its honest bound (not a success: test ``status``)
8     MAX_SEGMENTS     a hybrid model (the belt in event mode): more than ``max_segments``
                       switching events before the phase was known (chattering); ``phase`` is NaN
====  ===============  ==========================================================================

One vocabulary: a member name means the same code and the same thing in every status enum
(`CycleStatus`, `PhaseStatus`, `PRCStatus`, `HybridStatus`, `ReturnStatus`; tests/test_status.py
checks it), so ``SOLVER_FAILED`` is 5 and ``MAX_TIME`` 1 wherever they appear. A code means one
thing within one enum; the same number in two enums need not (``CycleStatus`` 1 is
``NEWTON_FAILED``). A new meaning takes a new name at the next code no enum uses for another
name. The table of every enum is docs/conventions.md#status-codes.
"""

import enum

import jax
import numpy as np


class StatusEnum(enum.IntEnum):
    """An integer status enum with a ``summary`` of status arrays.

    Every status enum of jaxphase derives from it (`CycleStatus`, `PhaseStatus`, `PRCStatus`,
    `HybridStatus`, `ReturnStatus`); code 0 is success in each, and ``SUCCESS`` names it in each
    (the one spelling; ``CONVERGED`` and ``OK`` are the printed names where files and summaries
    already use them). The table of codes is docs/conventions.md#status-codes.
    """

    @classmethod
    def name_of(cls, code) -> str:
        """The member name of one integer code (``"UNKNOWN(77)"`` for a code that is none)."""
        try:
            return cls(int(code)).name
        except ValueError:
            return f"UNKNOWN({int(code)})"

    @classmethod
    def describe(cls, status) -> str:
        """A status value as text: its name for a scalar (``"SUCCESS"``), the `summary` counts
        for an array (``"{CONVERGED: 3600}"``), the array's own repr under tracing."""
        if isinstance(status, jax.core.Tracer):
            return repr(status)
        s = np.asarray(status)
        if s.ndim == 0:
            return cls.name_of(s)
        return "{" + ", ".join(f"{k}: {v}" for k, v in cls.summary(s).items()) + "}"

    @classmethod
    def summary(cls, status) -> dict[str, int]:
        """Count of points per status name, e.g. ``{"CONVERGED": 39998, "EQUILIBRIUM": 2}``.
        Codes that are no member are counted too, as ``"UNKNOWN(77)"``, never dropped."""
        s = np.asarray(status).ravel()
        out = {m.name: int(np.sum(s == m.value)) for m in cls if np.any(s == m.value)}
        other = s[~np.isin(s, [m.value for m in cls])]
        for v in np.unique(other):
            out[f"UNKNOWN({int(v)})"] = int(np.sum(other == v))
        return out


class PhaseStatus(StatusEnum):
    CONVERGED = 0
    MAX_TIME = 1
    DIVERGED = 2
    INVALID_INPUT = 3
    EQUILIBRIUM = 4
    SOLVER_FAILED = 5
    OTHER_ATTRACTOR = 6
    ILL_CONDITIONED = 7
    MAX_SEGMENTS = 8
    #: The one spelling of success across status enums (an alias: the printed name stays
    #: ``CONVERGED``, which saved maps and summaries use).
    SUCCESS = 0


class CycleStatus(StatusEnum):
    """Status of ``find_limit_cycle``."""

    SUCCESS = 0
    NEWTON_FAILED = 1
    NO_OSCILLATION = 2
    UNSTABLE = 3
    MAX_STEPS = 4
    SOLVER_FAILED = 5
    NOT_PERIODIC = 6


CYCLE_MESSAGES = {
    CycleStatus.NEWTON_FAILED: (
        "find_limit_cycle: Newton shooting did not converge (no periodic orbit near the initial "
        "guess). Pass a better y0 or period_guess, or check the parameters."
    ),
    CycleStatus.NO_OSCILLATION: (
        "find_limit_cycle: no oscillation found: the trajectory from y0 settled on an equilibrium "
        "(or its period is far longer than period_guess). The model may have no stable limit "
        "cycle for these parameters; try another y0 or pass period_guess."
    ),
    CycleStatus.UNSTABLE: (
        "find_limit_cycle: the periodic orbit found is not stable (a non-trivial Floquet "
        "multiplier has modulus >= 1, or too close to 1 to tell: semistable): asymptotic phase "
        "is undefined around it. With "
        "throw=False the result carries the unstable orbit (period, states, multipliers)."
    ),
    CycleStatus.MAX_STEPS: (
        "find_limit_cycle: the integrator hit max_steps (a stiff cycle for an explicit solver, or "
        "a very long transient). Use solver=None (automatic stiff fallback), a stiff solver such "
        "as diffrax.Kvaerno5(), or raise max_steps. A stiff model can have an error floor above "
        "the default rtol = atol = 1e-12 (the stiff solver then rejects most steps): try "
        "rtol=atol=1e-10."
    ),
    CycleStatus.SOLVER_FAILED: (
        "find_limit_cycle: the integrator failed (non-finite state or step size underflow): the "
        "trajectory may blow up from y0, or the vector field returns NaN there."
    ),
    CycleStatus.NOT_PERIODIC: (
        "find_limit_cycle: the closed orbit found is not a periodic orbit of an autonomous flow: "
        "it has no Floquet multiplier within 1e-4 of 1 (a closure of a transient, or a "
        "right-hand side that is not autonomous). Try another y0 or period_guess."
    ),
}
