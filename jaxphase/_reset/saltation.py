"""The saltation matrix of a reset ``y -> R(y)`` at an event surface ``g(y) = 0``.

A trajectory that reaches the surface at ``y-`` (field ``f- = f(y-)``) jumps to ``y+ = R(y-)``
(field ``f+ = f(y+)``). A perturbation ``dy`` just before the event moves the event time by
``-grad_g . dy / (grad_g . f-)``, so just after it the perturbation is ``S dy`` with

    S = DR + (f+ - DR f-) grad_g^T / (grad_g . f-)

(Aizerman and Gantmacher 1958; Leine and Nijmeijer 2004). With ``R`` the identity it is the
switching saltation of a field that jumps at the surface (``jaxphase._nonsmooth.saltation``,
the belt's), ``I + (f+ - f-) grad_g^T / (grad_g . f-)``. A leaf module.
"""

from __future__ import annotations

import jax.numpy as jnp


def reset_saltation_matrix(f_minus, f_plus, reset_jacobian, grad_g):
    """``DR + (f_plus - DR f_minus) grad_g^T / (grad_g . f_minus)`` (shape ``(n, n)``)."""
    jump = f_plus - reset_jacobian @ f_minus
    return reset_jacobian + jnp.outer(jump, grad_g) / jnp.dot(grad_g, f_minus)
