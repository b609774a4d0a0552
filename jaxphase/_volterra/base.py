"""The Volterra model kind: integral and integro-differential equations with memory from ``t0``."""

from __future__ import annotations

import math
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int, PyTree

from .._models.base import AbstractOscillator
from .solve import QUADRATURES, solve

#: The most grid points one run may have (the scheme is O(N^2) in time, O(N) in memory).
MAX_POINTS = 200_000


class AbstractVolterraOscillator(AbstractOscillator):
    """Volterra integral and integro-differential equations (docs/volterra.md).

    The state ``y`` has ``n`` components; component ``i`` is an integral equation where
    ``integral_equations[i]`` is True (``y_i(t) = F_i(t, y, I)``) and an ODE elsewhere
    (``y_i'(t) = F_i(t, y, I)``), with ``F = volterra_field(t, y, integrals, args)`` and the ``m``
    integrals

        I_k(t) = int_t0^t (t - s)^-q_k  K_k(t - s)  g_k(t, s, y(s)) ds

    (``q_k = singular_exponents[k]`` in ``[0, 1)``; ``K = kernel_factor(lag, args)``, shape
    ``(m,)``, default 1; ``g = integrand(t, s, y_s, args)``, shape ``(m,)``). The memory starts at
    the run's ``t0``: the model is not autonomous (a run from a later point of a trajectory is
    another trajectory), so the cycle verbs refuse it.

    Solved by XPPAUT's scheme (volterra2.c): a fixed step ``h <= volterra_step``, the product
    trapezoid rule on the stored history (order 2; ``2 - q`` with a singular factor), implicit
    in the new point (Newton's method with the exact Jacobian; a point where it fails is NaN and
    ``ok`` False). ``O(N^2)`` work in the number of points ``N``, as XPPAUT.

    - `jaxphase.simulate` -> the scheme on a grid that holds the output times (the step is
      ``volterra_step`` or the largest divisor of the output spacing below it; ``rtol``, ``atol``
      and ``max_steps`` do not apply);
    - `jaxphase.volterra_solve` -> the scheme at a given step, with the integrals and Newton counts;
    - `jaxphase.find_limit_cycle`, `jaxphase.asymptotic_phase`, `jaxphase.phase_response`,
      `jaxphase.isochron_map` raise a ``ValueError``.

    The integral-equation components of ``y0`` are not used: they are solved from ``y_i = F_i(t0,
    y, 0)`` at the start (XPPAUT's start).

    Example:
        >>> class Renewal(jp.AbstractVolterraOscillator):    # u(t) = sin t + int_0^t u(s) ds
        ...     state_names = ("u",)
        ...     integral_equations = (True,)
        ...     singular_exponents = (0.0,)
        ...     def integrand(self, t, s, y_s, args):
        ...         return y_s[:1]
        ...     def volterra_field(self, t, y, integrals, args):
        ...         return jnp.sin(t) + integrals
        >>> jp.volterra_solve(Renewal(), 2.0, dt=0.01).ys[-1]   # (e^t + sin t - cos t)/2
    """

    kind: ClassVar[str] = "volterra"
    #: Which components are integral equations (the others are ODEs).
    integral_equations: ClassVar[tuple[bool, ...]]
    #: The exponent ``q`` of each integral's factor ``(t - s)^-q`` (0 for none).
    singular_exponents: ClassVar[tuple[float, ...]]
    #: The largest step of `jaxphase.simulate` (model time units); XPPAUT's default ``dt``.
    volterra_step: ClassVar[float] = 0.05
    #: `jaxphase.simulate`'s quadrature for ``int[q]`` (``"xppaut"``: XPPAUT's weights, order
    #: ``2 - q``; ``"product-trapezoid"``: order 2). The same for ``q = 0``.
    volterra_quadrature: ClassVar[str] = "xppaut"

    def kernel_factor(self, lag, args: PyTree = None) -> Float[Array, " m"]:
        """``K_k(lag)`` for each integral (a convolution kernel of the lag ``t - s``; default 1)."""
        return jnp.ones((len(self.singular_exponents),))

    def integrand(self, t, s, y_s: Float[Array, " n"], args: PyTree = None) -> Float[Array, " m"]:
        """``g_k(t, s, y(s))`` for each integral (``t`` the current time, ``s`` the
        integration variable)."""
        raise NotImplementedError

    def volterra_field(
        self, t, y: Float[Array, " n"], integrals: Float[Array, " m"], args: PyTree = None
    ) -> Float[Array, " n"]:
        """``F(t, y, I)``: an integral equation's value, an ODE's derivative."""
        raise NotImplementedError

    def vector_field(self, t, y, args=None):
        raise ValueError(
            f"{type(self).__name__} is a Volterra model: its right-hand side needs the "
            "integrals over the history (volterra_field(t, y, integrals, args)); use "
            "jp.simulate or jp.volterra_solve"
        )

    # -- the kind's kernels (called by the verbs; see AbstractOscillator) ----------------------

    def _simulate(self, y0s, ts, *, args, solver, rtol, atol, max_steps):
        if solver is not None:
            raise ValueError(
                f"solver does not apply to {type(self).__name__} (a Volterra model): it is "
                "solved by the implicit product-trapezoid scheme (volterra_step)"
            )
        del rtol, atol, max_steps
        t0, t1 = float(ts[0]), float(ts[-1])
        if t1 <= t0:
            raise ValueError(f"{type(self).__name__} (a Volterra model) integrates forward only")
        intervals = int(ts.shape[0]) - 1
        per = max(int(math.ceil((t1 - t0) / intervals / float(self.volterra_step) - 1e-9)), 1)
        num_steps = intervals * per
        _check_points(self, num_steps)
        h = (t1 - t0) / num_steps

        def one(y0):
            ys, _, ok, _ = solve(
                self, y0, t0, h, num_steps, args, 1e-11, 20, _quadrature(self.volterra_quadrature)
            )
            return ys[::per], ok

        return jax.vmap(one)(y0s)

    def _find_limit_cycle(self, **options):
        raise ValueError(_NO_CYCLE.format(type(self).__name__, "find_limit_cycle"))

    def _asymptotic_phase(self, cycle, y0s, **options):
        raise ValueError(_NO_CYCLE.format(type(self).__name__, "asymptotic_phase"))

    def _isochron_map(self, cycle, xs, ys, **options):
        raise ValueError(_NO_CYCLE.format(type(self).__name__, "isochron_map"))

    def _phase_response(self, cycle, **options):
        raise ValueError(_NO_CYCLE.format(type(self).__name__, "phase_response"))


_NO_CYCLE = (
    "{1} of {0} (a Volterra model) is not supported: its integrals run over the history from "
    "t = t0, so the model is not an autonomous flow (a run restarted from a state is another "
    "trajectory) and has no periodic orbit, phase or isochrons in the sense of an ODE; use "
    "jp.simulate or jp.volterra_solve"
)


def _quadrature(name):
    if name not in QUADRATURES:
        raise ValueError(f"quadrature must be one of {QUADRATURES}, got {name!r}")
    return name


def _check_points(model, num_steps):
    if num_steps > MAX_POINTS:
        raise ValueError(
            f"{type(model).__name__}: {num_steps} steps exceed the {MAX_POINTS} a Volterra run may "
            "have (the scheme is O(N^2)); use fewer output samples or a larger step"
        )


class VolterraSolution(eqx.Module):
    """Result of [`jaxphase.volterra_solve`][] (final).

    Attributes:
        ts: the grid ``t0 + k h``, ``(N + 1,)``.
        ys: the state on it, ``(N + 1, n)`` (the integral-equation components at ``t0`` solved
            from the equation; NaN from a point where Newton's method failed).
        integrals: the integrals ``I_k(t)`` on the grid, ``(N + 1, m)`` (0 at ``t0``).
        ok: whether every point converged (Newton step below ``newton_tol (1 + |y|)``) and is
            finite. It says that each step's implicit equation was solved, not how far the
            fixed-step scheme is from the exact solution (order 2, ``2 - q`` for XPPAUT's
            ``int[q]`` weights): halve ``dt`` to see that.
        newton_iterations: Newton iterations of each step, ``(N,)``.
    """

    ts: Float[Array, " N"]
    ys: Float[Array, "N n"]
    integrals: Float[Array, "N m"]
    ok: Bool[Array, ""]
    newton_iterations: Int[Array, " N1"]


def volterra_solve(
    model: AbstractVolterraOscillator,
    t1: float,
    *,
    y0=None,
    t0: float = 0.0,
    dt: float | None = None,
    args: PyTree = None,
    newton_tol: float = 1e-11,
    max_newton: int = 20,
    quadrature: str | None = None,
) -> VolterraSolution:
    """Solve a Volterra model on the uniform grid from ``t0`` to ``t1`` (XPPAUT's scheme).

    Arguments:
        model: an `AbstractVolterraOscillator` (``jp.load_ode`` of a file with ``int{...}``).
        t1: the end (model time units), after ``t0``.
        y0: the state at ``t0`` (default ``model.default_y0``); its integral-equation
            components are solved from the equation.
        dt: the step (default ``model.volterra_step``); the grid has ``N = ceil((t1 - t0) / dt)``
            steps of ``(t1 - t0) / N``.
        newton_tol: the Newton step's stopping size, relative to ``1 + |y|``.
        max_newton: the most Newton iterations per step.
        quadrature: for ``int[q]`` with ``q > 0``: ``"xppaut"`` (XPPAUT's weights: each cell's
            integral of ``(t - s)^-q`` split equally between its ends, order ``2 - q``) or
            ``"product-trapezoid"`` (the product trapezoid rule, order 2); default the model's
            ``volterra_quadrature`` (``"xppaut"``). Both are the trapezoid rule for ``q = 0``.

    Returns:
        `VolterraSolution`. ``ok`` False (and NaN from the failing point) where a step's Newton
        iteration did not converge.

    Example:
        >>> model = jp.load_ode("voltex1.ode")       # u(t) = sin t, exactly
        >>> sol = jp.volterra_solve(model, 5.0, dt=0.01)
        >>> float(abs(sol.ys[:, 0] - jnp.sin(sol.ts)).max())   # 3.9e-6: order 2
    """
    if getattr(model, "kind", None) != "volterra":
        raise ValueError(f"volterra_solve needs a Volterra model, got {type(model).__name__}")
    t0, t1 = float(t0), float(t1)
    if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
        raise ValueError(f"t1 must be finite and after t0 = {t0}, got {t1}")
    dt = float(model.volterra_step if dt is None else dt)
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be positive, got {dt}")
    if not (0 < newton_tol < 1) or int(max_newton) < 1:
        raise ValueError(
            f"need 0 < newton_tol < 1 and max_newton >= 1, got {newton_tol}, {max_newton}"
        )
    num_steps = max(int(math.ceil((t1 - t0) / dt - 1e-9)), 1)
    _check_points(model, num_steps)
    h = (t1 - t0) / num_steps
    y0 = jnp.asarray(model.default_y0 if y0 is None else y0, dtype=float)
    if y0.shape != (model.n,):
        raise ValueError(f"y0 must have shape ({model.n},), got {y0.shape}")
    quadrature = _quadrature(model.volterra_quadrature if quadrature is None else quadrature)
    ys, ks, ok, its = solve(
        model, y0, t0, h, num_steps, args, float(newton_tol), int(max_newton), quadrature
    )
    ts = t0 + h * jnp.arange(num_steps + 1, dtype=float)
    return VolterraSolution(ts=ts, ys=ys, integrals=ks, ok=ok, newton_iterations=its)
