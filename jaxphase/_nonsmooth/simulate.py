"""`jp.simulate` of the belt in event mode: `hybrid_simulate` at the output times.

The belt's ``vector_field`` in event mode is the Filippov field, for evaluation only: a plain
ODE solver on it steps across the switching surface without locating the switches. So
`jp.simulate` goes to the event-driven integration (events.py): slip arcs ended by diffrax
events located by Newton's method, exact stick arcs, the switching rule of Eq. 9. The state is
continuous at every switch (only the field changes), so no side has to be chosen at an event.

``ok`` is False where `hybrid_simulate`'s status is not OK: a slip arc failed (``max_steps``,
step-size underflow, an event not located), more than ``MAX_EVENTS`` switches (chattering),
or a non-finite initial state; its samples are NaN from the failure on.
"""

from __future__ import annotations

import numpy as np

from .events import HybridStatus, hybrid_simulate

#: Switching events per trajectory at most (`hybrid_simulate`'s ``max_segments``; the cycle
#: has two per period, so 100 000 allow ~80 000 time units).
MAX_EVENTS = 100_000
#: `jp.simulate`'s default ``max_steps`` (per trajectory there) stands for `hybrid_simulate`'s
#: default per slip arc (the same compiled kernel as a direct call).
_VERB_MAX_STEPS, _ARC_MAX_STEPS = 1_000_000, 16_384


def simulate_hook(model, y0s, ts, *, args, solver, rtol, atol, max_steps):
    """`BeltFriction._simulate`: ``(ys, ok)``, or ``NotImplemented`` in smooth mode (an ODE
    like any other)."""
    if model.mode != "event":
        return NotImplemented
    if args is not None:
        raise ValueError(
            "args does not apply to BeltFriction in event mode (the model's fields are its "
            "parameters)"
        )
    if solver is not None:
        raise ValueError(
            "solver does not apply to BeltFriction in event mode: slip arcs are integrated with "
            "Dopri8 and their events located by Newton's method (pass rtol/atol)"
        )
    t = np.asarray(ts)
    if not t[-1] > t[0]:
        raise ValueError("BeltFriction in event mode integrates forward only (t1 > t0)")
    run = hybrid_simulate(
        model,
        y0s,
        float(t[-1]),
        t0=float(t[0]),
        ts=ts,
        rtol=rtol,
        atol=atol,
        max_steps=_ARC_MAX_STEPS if max_steps == _VERB_MAX_STEPS else int(max_steps),
        max_segments=MAX_EVENTS,
        # No escape test: simulate integrates the model as it is (a trajectory outside the
        # unstable large oscillation grows; it fails only where the solver does).
        escape_amplitude=np.inf,
    )
    return run.ys, run.status == HybridStatus.OK
