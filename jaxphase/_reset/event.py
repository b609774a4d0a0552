"""Several reset events: their description, and what happens at the instant one fires.

A reset model has events ``i = 0, ..., K - 1``, each an event function ``g_i(y)``, a direction
``d_i`` (+1: ``g_i`` crosses zero from below; -1: from above) and a reset map ``R_i``. Written
through ``v_i(y) = d_i g_i(y)``, event ``i`` fires where ``v_i`` crosses zero upwards.

At the instant event ``k`` fires (state ``y-``), XPPAUT's order is followed (its ``flags.c``,
``one_flag_step``):

1. **Simultaneous events.** Every event ``j`` whose own crossing is within ``SIMULTANEOUS_TOL``
   (relative to the segment's duration, at least 1) of ``k``'s -- estimated by one Newton step
   ``-v_j(y-) / (grad v_j . f(y-))`` with ``grad v_j . f(y-) > 0`` -- fires at the same instant.
   All of them are applied **in the order of the events** (the file's order of ``global``
   lines), each reset seeing the state left by the previous one: ``y+ = R_jm(...R_j1(y-))``.
   XPPAUT does the same (its flags hit in one step are applied in file order, each assignment
   setting the variable before the next formula is evaluated).
2. **Cascades.** After that, an event not yet applied whose ``v_j`` was ``<= 0`` at ``y-`` and
   is ``>= 0`` after the resets (by more than 1e-10, XPPAUT's ``tolmin``) was crossed by the
   reset itself: it fires too, at the same instant, and the rounds repeat (each event at most
   once per instant) until none is new. In XPPAUT's ``delta.ode`` a pulse that pushes the
   other oscillator past threshold makes it fire at once.

3. **Leaving a surface.** A segment that starts on an event's surface (within
   ``ON_SURFACE_TOL``) or past it does not fire that event until ``v_j`` has come back below
   zero: a reset that leaves the state on a surface (an event that changes only other states)
   does not fire again at once. (XPPAUT's strict ``f0 < 0`` test makes this depend on the
   rounding of its interpolated event state.)

A cycle through a cascade is smooth in its start (the cascade persists under small
perturbations when the reset lands strictly past the surface); a cycle through simultaneous
crossings is not (which event comes first depends on the perturbation), and `find_limit_cycle`
does not report SUCCESS for it (docs/resets.md). A leaf module.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

#: Two events whose crossings are this close (relative to the segment's duration, at least 1)
#: fire at the same instant.
SIMULTANEOUS_TOL = 1e-9
#: A segment that starts within this (relative to ``1 + max |y|``) of an event's surface, or
#: past it, does not fire that event until it has come back below: a reset that leaves the
#: state on a surface (``v -> v`` at ``v = 1/2``) does not re-fire at once.
ON_SURFACE_TOL = 1e-9
#: XPPAUT's ``tolmin``: a reset must move ``v_j`` by more than this to trigger a cascade.
CASCADE_TOL = 1e-10


class ResetEvent(NamedTuple):
    """One reset event of an `AbstractResetOscillator` (see ``events``).

    Attributes:
        condition: ``g(y) -> scalar``; the event fires where it crosses zero in ``direction``.
        reset: ``R(y) -> y`` (same shape), the state just after the event.
        direction: +1 (``g`` from negative to positive, the default) or -1.
    """

    condition: Callable
    reset: Callable
    direction: int = 1


def check_events(model) -> tuple[ResetEvent, ...]:
    events = tuple(model.events())
    if not events:
        raise ValueError(f"{type(model).__name__}.events() returned no events")
    for i, e in enumerate(events):
        if not isinstance(e, ResetEvent):
            raise ValueError(
                f"{type(model).__name__}.events()[{i}] must be a jp.ResetEvent, got "
                f"{type(e).__name__}"
            )
        if e.direction not in (1, -1):
            raise ValueError(
                f"{type(model).__name__}.events()[{i}].direction must be +1 or -1, got "
                f"{e.direction!r}"
            )
    return events


def event_values(model, y):
    """``(v_0(y), ..., v_{K-1}(y))``, ``v_i = d_i g_i``: negative before each event."""
    return jnp.stack(
        [e.direction * jnp.asarray(e.condition(y), dtype=y.dtype) for e in model.events()]
    )


def apply_set(model, y, mask):
    """The resets of the events in ``mask`` (bool ``(K,)``), in the events' order."""
    for i, e in enumerate(model.events()):
        y = jnp.where(mask[i], jnp.asarray(e.reset(y), dtype=y.dtype), y)
    return y


def simultaneous(model, y_minus, k, tau):
    """The events that fire at the instant event ``k`` fires at ``y-`` (rule 1 above)."""
    f = jnp.asarray(model.vector_field(0.0, y_minus, None), dtype=y_minus.dtype)
    v, dv = jax.jvp(lambda z: event_values(model, z), (y_minus,), (f,))
    K = v.shape[0]
    dt = -v / jnp.where(dv > 0, dv, 1.0)
    tol = SIMULTANEOUS_TOL * jnp.maximum(tau, 1.0)
    same = (dv > 0) & (jnp.abs(dt) <= tol)
    return same | (jnp.arange(K) == k)


def instant(model, y_minus, first):
    """The state just after an instant whose first-round events are ``first`` (bool ``(K,)``),
    with the cascades (rule 2). Returns ``(y+, applied)``, ``applied`` the events that fired;
    the rounds of the cascade are returned as ``rounds`` (``(K, K)`` bool, round r's new events)
    so that the Jacobian of the instant map can be taken with the masks held fixed."""
    K = first.shape[0]
    v0 = event_values(model, y_minus)
    y = apply_set(model, y_minus, first)
    applied = first
    rounds = [first]
    for _ in range(K - 1):
        v1 = event_values(model, y)
        new = ~applied & (v0 <= 0) & (v1 >= 0) & (jnp.abs(v1 - v0) > CASCADE_TOL)
        y = apply_set(model, y, new)
        applied = applied | new
        rounds.append(new)
    return y, applied, jnp.stack(rounds)


def instant_map(model, y_minus, rounds):
    """The instant's reset map with its rounds held fixed (for its Jacobian)."""
    y = y_minus
    for r in range(rounds.shape[0]):
        y = apply_set(model, y, rounds[r])
    return y
