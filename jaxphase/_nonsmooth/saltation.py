"""Saltation (jump) matrices and event-time sensitivities by the implicit function theorem.

At an event ``h(y) = 0`` where the vector field jumps from ``f_minus`` to ``f_plus``, a
perturbation ``dy`` just before the event maps to

    dy+ = S dy-,   S = I + (f_plus - f_minus) grad_h^T / (grad_h . f_minus)

(Aizerman and Gantmacher 1958; Leine and Nijmeijer 2004). Event times are never differentiated
through diffrax's event machinery (open upstream issues); instead the event time of a solve that
ended at ``tbar`` is written as the first-order correction

    t_e(p) = tbar - h(y(tbar; p)) / stop_gradient(grad_h . f)

whose value is ``tbar`` (``h ~ 0`` there) and whose derivative is the implicit-function-theorem
derivative ``-(grad_h . dy/dp) / (grad_h . f)``; ``y(tbar; p)`` comes from an ordinary
fixed-interval diffrax solve, which autodiff handles.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def saltation_matrix(f_minus, f_plus, grad_h):
    """``I + (f_plus - f_minus) grad_h^T / (grad_h . f_minus)`` (shape ``(n, n)``)."""
    n = f_minus.shape[0]
    return jnp.eye(n) + jnp.outer(f_plus - f_minus, grad_h) / jnp.dot(grad_h, f_minus)


def ift_event_correction(h_value, dh_dt):
    """``-h / stop_gradient(dh/dt)``: zero in value, the IFT event-time derivative in gradient."""
    return -h_value / jax.lax.stop_gradient(dh_dt)
