"""A lean explicit Runge-Kutta integrator: the tableau of a diffrax solver and diffrax's
``PIDController`` step-size control (I-controller, RMS norm), in one ``lax.while_loop`` that
evaluates the vector field once per iteration (a stage or the first evaluation).

Why: a ``diffrax.diffeqsolve`` is a general program (solver state, saving machinery, events,
progress meter, error checks) that XLA compiled in 1-3 s per solve on a 2-core CPU, and the
cycle's shooting, variational equation, flow-error estimate, turn check, adjoint samples and
first guess are such solves, compiled in every cold process (issue 27). This loop takes the same
steps (same tableau, same first step, same acceptance test, same step factor, same clipping to
``t1``, the stage sums on the increments as diffrax adds them, dense output through the solver's
own interpolation class) with a fraction of the program: the numbers agree with ``diffeqsolve``
to rounding (tests/test_rk.py). The stages are not unrolled: on XLA-CPU every copy of a model's
right-hand side is compiled on its own (an .ode file's ``tanh`` and ``cosh``: 0.2-0.3 s per copy),
and an unrolled Dopri8 step holds 13 copies (measured on ml1.ode, one flow to ``t1``: unrolled
stages 2.0 s of XLA compilation, 0.4 s of it a chain of ``nextafter`` since replaced by
`_before`; this loop 0.7-0.9 s; diffrax 0.8-1.0 s; with 4096 dense outputs 1.0-1.5 s against
2.2-3.3 s for diffrax).

Only for the explicit solvers whose tableau and interpolation are reproduced (`is_lean`);
implicit and stiff solvers (Kvaerno5), events and SDEs keep diffrax. Forward-mode derivatives
only (a ``while_loop``): reverse mode goes through diffrax (`jaxphase._prc.adjoint.AdjointPRC`).
"""

from __future__ import annotations

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np

#: The solvers the lean loop reproduces exactly: an explicit tableau with an embedded error
#: estimate, FSAL, and a dense-output class built from the stage increments.
_LEAN = (dfx.Dopri8, dfx.Dopri5, dfx.Tsit5, dfx.Bosh3)

#: Result codes, as diffrax's: 0 successful, 1 max_steps reached.
SUCCESSFUL, MAX_STEPS = 0, 1


def is_lean(solver) -> bool:
    """Whether ``solver`` is integrated by `rk_solve` (exactly one of `_LEAN`, unsubclassed, so
    that its tableau, error order and interpolation are the ones reproduced)."""
    return type(solver) in _LEAN


def _parts(solver):
    tab = solver.tableau
    a_rows = [np.asarray(a, dtype=float) for a in tab.a_lower]
    cs = np.asarray(tab.c, dtype=float)
    b_sol = np.asarray(tab.b_sol, dtype=float)
    b_err = np.asarray(tab.b_error, dtype=float)
    # FSAL with the last stage at (t + h, y1): its increment is the next step's first.
    fsal = bool(tab.fsal) and float(cs[-1]) == 1.0 and np.allclose(a_rows[-1], b_sol[:-1])
    order = float(solver.error_order(dfx.ODETerm(lambda t, y, a: y)))
    return a_rows, cs, b_sol, b_err, fsal, order


def _rms(x, size):
    return jnp.sqrt(jnp.sum(x * x) / size)


def _before(t1, ulps: int):
    """``t1`` moved ``ulps`` representable numbers toward minus infinity (``nextafter``
    ``ulps`` times, as integer arithmetic on the bits: 100 chained ``nextafter`` cost 0.4 s of
    XLA compilation)."""
    bits = jax.lax.bitcast_convert_type(t1, jnp.int64)
    # Positive numbers decrease with their bits, negative ones grow in magnitude; from 0 the
    # next numbers below are the negative subnormals (bits of -0.0 plus ulps).
    neg_zero = jax.lax.bitcast_convert_type(jnp.asarray(-0.0, t1.dtype), jnp.int64)
    moved = jnp.where(t1 > 0, bits - ulps, jnp.where(t1 < 0, bits + ulps, neg_zero + ulps))
    return jnp.where(jnp.isfinite(t1), jax.lax.bitcast_convert_type(moved, t1.dtype), t1)


def rk_solve(
    field,
    y0,
    t0,
    t1,
    *,
    solver,
    rtol,
    atol,
    max_steps: int,
    ts=None,
    num_saved: int | None = None,
    num_controlled: int | None = None,
):
    """Integrate ``y' = field(t, y)`` (``y`` a 1-D float64 array) from ``t0`` to ``t1`` (either
    direction: backward, as diffrax, forward in ``-t`` with the field negated).

    The steps are diffrax's for ``diffeqsolve(ODETerm(field), solver, t0, t1, None, y0,
    stepsize_controller=PIDController(rtol, atol))``: a first step of 0.01, a step kept where
    the RMS norm of ``error / (atol + rtol max(|y0|, |y1|))`` is below 1, the next step
    ``h * clip(0.9 err^(-1/order), 1, 10)`` after a kept step and ``clip(..., 0.2, 0.9)`` after a
    rejected one, a NaN error counted as infinite, ``t1`` reached by clipping within 100 ULP.
    Same steps, so the same numbers to rounding (the stage sums are added in another order).

    One evaluation of ``field`` per loop iteration, for the first stage as for every other: the
    field appears once in the program. On XLA-CPU each copy of a model's right-hand side is
    compiled on its own (Morris-Lecar's tanh and cosh: ~0.2 s per copy), and an unrolled Dopri8
    step holds 13 of them.

    Arguments:
        ts: times from ``t0`` toward ``t1`` (increasing forward, decreasing backward) at which the first ``num_saved`` components (all by
            default) are saved, by the solver's own dense output.
        num_controlled: only the first components enter the error norm (and the initial
            step); the rest ride along uncontrolled (a quadrature, see
            `jaxphase._cycle.flow._variational`).

    Returns ``(y1, ys, result, num_steps)``: the state at ``t1`` (the last state reached where
    the steps ran out), the saved states (``inf`` where not reached; ``None`` without ``ts``),
    `SUCCESSFUL` or `MAX_STEPS`, and the number of steps tried (kept and rejected), as
    diffrax's ``stats["num_steps"]``.

    Derivatives (forward mode, through the loop): the step sizes are not differentiated, the
    times move with ``t0``, the last step ends at ``t1`` (and the save times ``ts`` carry their
    own tangents), so the tangent is the exact derivative of the Runge-Kutta map over the chosen
    steps (a consistent discretisation of the variational equation), ``d y1 / d t1`` is the last
    step's derivative in its length, and a shift of ``t0`` moves every evaluation of a
    time-dependent field with it (the adjoint equation on the cycle's interpolant).
    """
    sg = jax.lax.stop_gradient
    a_rows, cs, b_sol, b_err, fsal, order = _parts(solver)
    if not fsal:  # every solver of _LEAN is FSAL
        raise ValueError(f"rk_solve needs an FSAL tableau, got {type(solver).__name__}")
    y0 = jnp.asarray(y0)
    n = y0.shape[0]
    nc = n if num_controlled is None else num_controlled
    ns = n if num_saved is None else num_saved
    dtype = y0.dtype
    t0 = jnp.asarray(t0, dtype)
    t1 = jnp.asarray(t1, dtype)
    # Backward (t1 < t0) as diffrax does it: forward in tau = -t, the field negated.
    d = sg(jnp.where(t0 < t1, 1.0, -1.0).astype(dtype))
    t0, t1 = d * t0, d * t1
    user_field = field
    field = lambda tau, y: d * user_field(d * tau, y)
    if ts is not None:
        ts = d * ts
    t0_p, t1_p = sg(t0), sg(t1)
    # Zero, with t0's tangent: every time of the solve moves with t0 (the steps are not
    # differentiated), as in diffrax, where the times are t0 plus the steps.
    shift = t0 - t0_p
    floor = _before(t1_p, 100)  # diffrax's _clip_to_end: within 100 ULP of t1 is t1
    inv_order = 1.0 / order
    S = len(a_rows) + 1
    A = np.zeros((S, S))
    for j, a in enumerate(a_rows):
        A[j + 1, : len(a)] = a
    C = jnp.asarray(np.concatenate([[0.0], cs]))
    A = jnp.asarray(A)
    m = 0 if ts is None else ts.shape[0]
    interp_cls = solver.interpolation_cls

    def scaled(e, ya, yb):
        # diffrax: a NaN candidate is measured as if it were y0; a NaN error as infinite.
        yb = jnp.where(jnp.any(jnp.isnan(yb)), ya, yb)
        e = jnp.where(jnp.isnan(e), jnp.inf, e)
        return _rms((e / (atol + rtol * jnp.maximum(jnp.abs(ya), jnp.abs(yb))))[:nc], nc)

    def save(ys, idx, t_lo, t_hi, y, y1, K, h):
        """Dense output at every save time up to ``t_hi`` not saved yet."""
        interp = interp_cls(t0=t_lo, t1=t_hi, y0=y[:ns], y1=y1[:ns], k=h * K[:, :ns])
        t_hi_p = sg(t_hi)

        def cond(c):
            i, _ = c
            return (i < m) & (sg(ts[jnp.minimum(i, m - 1)]) <= t_hi_p)

        def body(c):
            i, ys = c
            return i + 1, ys.at[i].set(interp.evaluate(ts[i]))

        return jax.lax.while_loop(cond, body, (idx, ys))

    def end_of_step(c):
        # All stages known: the step's solution, error, acceptance, the next step, the saves.
        tprev, tnext, y, K, ys, idx, steps = (
            c["tprev"],
            c["tnext"],
            c["y"],
            c["K"],
            c["ys"],
            c["idx"],
            c["steps"],
        )
        t_lo = tprev + shift
        t_hi = jnp.where(tnext == t1_p, t1, tnext + shift)
        h = t_hi - t_lo
        # On the increments h f, as diffrax sums them (the same rounding, so the same steps).
        Kh = h * K
        y1 = y + b_sol @ Kh
        err = sg(b_err @ Kh)
        e = scaled(err, sg(y), sg(y1))
        keep = e < 1.0
        factor = jnp.clip(
            0.9 * (1.0 / e) ** inv_order,
            jnp.where(keep, 1.0, 0.2),
            jnp.where(keep, 10.0, 0.9),
        )
        next_t0 = jnp.where(keep, tnext, tprev)
        next_t1 = next_t0 + sg(h) * factor
        new_prev = jnp.minimum(next_t0, t1_p)
        new_next = jnp.where(
            next_t1 > floor,
            jnp.where(keep, t1_p, new_prev + 0.5 * (t1_p - new_prev)),
            next_t1,
        )
        if ys is not None:
            idx, ys = jax.lax.cond(
                keep,
                lambda: save(ys, idx, t_lo, t_hi, y, y1, K, h),
                lambda: (idx, ys),
            )
        # FSAL: the last stage (at t + h, y1) is the next step's first.
        K0 = jnp.where(keep, K[S - 1], K[0])
        return dict(
            c,
            tprev=new_prev,
            tnext=new_next,
            y=jnp.where(keep, y1, y),
            K=jnp.zeros_like(K).at[0].set(K0),
            ys=ys,
            idx=idx,
            steps=steps + 1,
            j=jnp.asarray(1),
        )

    def query(c):
        """Where this iteration evaluates the field: ``(t0, y0)`` first, then stage j of the
        current step."""
        j = c["j"]
        t_lo = c["tprev"] + shift
        h = jnp.where(c["tnext"] == t1_p, t1, c["tnext"] + shift) - t_lo
        first = c["phase"] == 0
        t = jnp.where(first, t0, t_lo + C[j] * h)
        y = jnp.where(first, y0, c["y"] + A[j] @ (h * c["K"]))
        return t, y

    def body(c):
        t, y = query(c)
        f = field(t, y)

        def first(c):
            return dict(c, K=c["K"].at[0].set(f), phase=jnp.asarray(1))

        def stage(c):
            c = dict(c, K=c["K"].at[c["j"]].set(f), j=c["j"] + 1)
            return jax.lax.cond(c["j"] == S, end_of_step, lambda c: c, c)

        return jax.lax.cond(c["phase"] == 0, first, stage, c)

    def cond(c):
        return (c["phase"] == 0) | ((c["tprev"] < t1_p) & (c["steps"] < max_steps))

    # diffrax's first step with dt0=None is 0.01 time units whatever the model: its initial
    # step selection applies to a bare ODETerm only, and diffeqsolve hands it a wrapped term.
    dt0 = jnp.asarray(0.01, dtype)
    init = dict(
        tprev=t0_p,
        tnext=jnp.minimum(t0_p + dt0, t1_p),
        y=y0,
        K=jnp.zeros((S, n), dtype),
        ys=None if ts is None else jnp.full((m, ns), jnp.inf, dtype),
        idx=jnp.asarray(0),
        steps=jnp.asarray(0),
        j=jnp.asarray(1),
        phase=jnp.asarray(0),
    )
    c = jax.lax.while_loop(cond, body, init)
    result = jnp.where(c["tprev"] < t1_p, MAX_STEPS, SUCCESSFUL)
    return c["y"], c["ys"], result, c["steps"]
