"""Smooth replacements of the sign functions of dry friction (smoothed mode of `BeltFriction`).

A naive smoothing ``sgn(u) -> tanh(u / eps)`` of the Coulomb and Stribeck terms (paper Eqs. 6, 8)
keeps only the *kinetic* friction, whose magnitude at zero slip is ``|beta + gamma|`` (25.3 for
the paper's values). The *static* limit ``mu`` (100) that holds the block on the belt while
``|k (1 - x)| < mu`` (Eq. 9) would be lost: the smoothed block would never stick.

`static_friction` restores it with an odd bump of width ``STATIC_WIDTH * eps`` in the relative
velocity whose height fills the gap between the kinetic friction and ``mu``, so that the
friction force, as a function of slip velocity, rises from 0 to exactly ``mu`` at
``|u| = STATIC_WIDTH * eps`` and decays to the kinetic law within a few bump widths. While the
spring force is below ``mu`` the smoothed block creeps on the belt with ``|u| < STATIC_WIDTH * eps``
(the smooth image of sticking); when it exceeds ``mu`` the slow manifold folds and the block
breaks away, as in the event mode. The creep is the O(eps) bias of the smoothed period.
"""

from __future__ import annotations

import jax.numpy as jnp

#: Where (in units of eps) the static bump peaks. tanh(4) = 0.99933, so the kinetic part has
#: reached its full value there, the peak of the total friction is mu to ~1e-4 N
#: (independent of eps), and the creep speed during stick stays below 4 eps.
STATIC_WIDTH = 4.0


def smooth_sign(u, eps):
    """``tanh(u / eps)``: the smoothed ``sgn(u)`` (slope ``1 / eps`` at 0)."""
    return jnp.tanh(u / eps)


def smooth_abs(u, eps):
    """``sqrt(u^2 + eps^2) - eps``: a C-infinity ``|u|`` that is exactly 0 at ``u = 0``."""
    return jnp.sqrt(u * u + eps * eps) - eps


def bump(s):
    """``s exp((1 - s^2) / 2)``: odd, maximum exactly 1 at ``s = 1``, Gaussian tails."""
    return s * jnp.exp(0.5 * (1.0 - s * s))


def static_friction(u, eps, gap):
    """The static part of the smoothed friction magnitude (same sign as ``u``).

    ``gap`` is ``mu - K0 tanh(STATIC_WIDTH)`` where ``K0 = |beta + gamma|`` is the kinetic
    friction at zero slip, so that kinetic plus static friction equals ``mu`` at the bump's peak.
    """
    return gap * bump(u / (STATIC_WIDTH * eps))
