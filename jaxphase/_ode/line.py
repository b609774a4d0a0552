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


# -- a variable on a circle: XPPAUT's @ fold=x ---------------------------------------------------


def circle_model(spec, field, params, *, y0, period, make, **kwargs):
    """A one-variable file whose variable is folded onto a circle of length ``period``
    (``@ fold=x``, ``@ tor_per=L``, XPPAUT's default 2 pi): a phase model ``x' = f(x)``.

    It rotates where ``f`` keeps one sign, with period ``T = integral_0^L dx / |f|``. It is
    made a reset model (``make``: `ODEFileResetOscillator`): in the direction of rotation (the
    sign of ``f`` at the initial state) the event is ``x = L`` crossed upwards, reset
    ``x -> x - L`` (or ``x = 0`` crossed downwards, reset ``x -> x + L``), so every verb of a
    reset model applies: the period, the phase (zero at ``x = 0``), the PRC (``Z = omega /
    f(x)``: the reset's saltation factor is 1, since ``f(0) = f(L)``). The initial state is
    folded into the circle ``[0, L)`` (``(0, L]`` rotating downwards)."""
    import jax.numpy as jnp
    import numpy as np

    from .errors import ODEFileError

    name, _, line = spec.states[0]

    def refuse(msg):
        return ODEFileError(spec.file, line, msg, "fold")

    if not (np.isfinite(period) and period > 0):
        raise refuse(f"@ tor_per={period!r}: the circle's length must be a positive number")
    f0 = float(np.asarray(field(0.0, jnp.asarray(y0, dtype=float), params))[0])
    if not np.isfinite(f0) or f0 == 0.0:
        raise refuse(
            f"{name}' = {f0} at the initial state {name} = {y0[0]}: no direction of rotation "
            "(an equilibrium, or a field that is not defined there); start elsewhere"
        )
    direction = 1 if f0 > 0 else -1
    x0 = float(np.mod(y0[0], period))
    if direction < 0 and x0 == 0.0:
        x0 = float(period)
    length = float(period)
    if direction > 0:

        def event(y, p):
            return y[0] - length

        def reset(y, p):
            return y - length
    else:

        def event(y, p):
            return y[0]

        def reset(y, p):
            return y + length

    return make(field, event, reset, params, y0=[x0], direction=direction, **kwargs)
