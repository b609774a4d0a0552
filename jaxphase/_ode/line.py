"""One-variable .ode files: a flow on the line, which loads but has no periodic orbit.

An autonomous scalar ODE ``x' = f(x)`` is monotone along every solution (``f`` keeps its sign
between equilibria), so no solution is periodic: such a file (greg.ode, tst.ode, and the
one-variable DAEs of XPPAUT's examples, dae*.ode) loads as an `ODEFileOscillator` that
`simulate` and the other trajectory tools accept, while the cycle-based verbs
(`find_limit_cycle`, `asymptotic_phase`, `isochron_map`, `phase_response`) raise a
``ValueError`` naming the file before anything is traced. A one-variable file with a
``global`` reset (integrate-and-fire) oscillates and is a reset model instead (events.py).
"""

from __future__ import annotations


def no_cycle_message(model, verb: str) -> str:
    """Why ``verb`` has nothing to do on a one-variable model."""
    name = model.state_names[0]
    forced = (
        " (this one also reads t: a forced scalar equation may have periodic solutions, but "
        f"{verb} needs an autonomous field)"
        if getattr(model, "explicit_time", False)
        else ""
    )
    return (
        f"{model.source}: one state variable ({name}): {name}' = f({name}) is a flow on the "
        f"line, every solution is monotone, so it has no periodic orbit and {verb} has no "
        f"cycle to work on{forced}; simulate it, or add a variable, or a global reset "
        "(integrate-and-fire)"
    )


def refuse(model, verb: str):
    """The cycle verbs' hook: raise for a one-variable model, else leave it to the verb."""
    if model.n == 1:
        raise ValueError(no_cycle_message(model, verb))
    return NotImplemented
