"""The infinitesimal PRC by forward-mode autodiff through the solver."""

from __future__ import annotations

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp

from .adjoint import left_floquet_vector
from .base import AbstractPRCMethod, PRCStatus, normalisation_residual


class AutodiffPRC(AbstractPRCMethod):
    """The PRC from Jacobians of the flow, obtained by ``jax.jacfwd`` through diffrax.

    For each phase ``theta`` the flow's Jacobian ``M_K(theta) = d phi_{K T} / d y`` at
    ``gamma(theta)`` is computed by forward-mode autodiff (``diffrax.ForwardMode``), then:

    - ``periods=None`` (default): ``Z(theta)`` is the left eigenvector of the one-period
      monodromy ``M_1(theta)`` for the multiplier 1, normalised ``Z . F = omega`` (exact up to
      the solver tolerance; no adjoint equation is used);
    - ``periods=K``: ``Z(theta)`` is the autodiff gradient of the asymptotic phase estimated after
      ``K`` periods, ``grad_y [pi(phi_{KT}(y))]`` with ``pi`` the nearest-point phase on the cycle,
      ``= omega F^T M_K / |F|^2``. Its error falls like ``|lambda_2|^K`` (the slowest non-trivial
      Floquet multiplier): the "gradient of the asymptotic phase" definition of the PRC.

    The phases are independent, so they are vmapped. ``Z . F = omega`` holds by construction in
    both modes; the reported residual checks it.

    ``adjoint=diffrax.ForwardMode()`` is the fast choice but cannot be reverse-differentiated;
    to take ``jax.grad`` of this PRC with respect to model parameters pass
    ``adjoint=diffrax.DirectAdjoint()`` (or use `AdjointPRC`).

    Example:
        >>> prc = jp.phase_response(model, cycle, method=jp.AutodiffPRC())
        >>> prc3 = jp.phase_response(model, cycle, method=jp.AutodiffPRC(periods=3))
    """

    periods: int | None = eqx.field(static=True, default=None)
    solver: dfx.AbstractSolver = dfx.Dopri8()
    rtol: float = eqx.field(static=True, default=1e-11)
    atol: float = eqx.field(static=True, default=1e-11)
    max_steps: int = eqx.field(static=True, default=100_000)
    adjoint: dfx.AbstractAdjoint = dfx.ForwardMode()
    norm_tol: float = eqx.field(static=True, default=1e-6)

    def __check_init__(self):
        if self.periods is not None and not (
            int(self.periods) == self.periods and self.periods >= 1
        ):
            raise ValueError(f"periods must be None or an integer >= 1, got {self.periods}")

    def samples(self, model, cycle, theta, args):
        k = 1 if self.periods is None else int(self.periods)
        t1 = k * cycle.period
        omega = cycle.omega

        def flow(y):
            sol = dfx.diffeqsolve(
                dfx.ODETerm(model.vector_field),
                self.solver,
                0.0,
                t1,
                None,
                y,
                args=args,
                stepsize_controller=dfx.PIDController(rtol=self.rtol, atol=self.atol),
                adjoint=self.adjoint,
                max_steps=self.max_steps,
                throw=False,
            )
            return sol.ys[-1], sol.result == dfx.RESULTS.successful

        def one(th):
            y = cycle.state(th)
            f = model.vector_field(0.0, y, args)
            jac, ok = jax.jacfwd(flow, has_aux=True)(y)
            if self.periods is None:
                z = left_floquet_vector(jac, f, omega)
            else:
                z = omega * (f @ jac) / jnp.sum(f * f)
            return z, ok

        Z, ok = jax.vmap(one)(theta)
        residual, dots = normalisation_residual(model, cycle, theta, Z, ok, args)
        bad_norm = jnp.abs(dots - omega) / omega > self.norm_tol
        status = jnp.where(
            ~ok,
            PRCStatus.SOLVER_FAILED,
            jnp.where(bad_norm, PRCStatus.NOT_NORMALISED, PRCStatus.SUCCESS),
        )
        return Z, status, residual
