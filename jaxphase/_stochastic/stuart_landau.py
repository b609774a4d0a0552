"""Closed forms for the isotropic noisy Stuart–Landau oscillator (the analytic test case).

``dz = [(1 + i omega) z - (1 + i c)|z|^2 z] dt + sqrt(2 D) (dW_1 + i dW_2)``. In polar form
``dr = (r - r^3 + D / r) dt + sqrt(2D) dW_r`` and ``dphi = (omega - c r^2) dt + sqrt(2D)/r dW_phi``.
The stationary radial density is ``rho(r) ~ r exp((r^2/2 - r^4/4) / D)``, so ``u = r^2`` is a
Gaussian ``N(1, 2D)`` truncated to ``u > 0``. The mean frequency is ``<omega - c r^2>_rho`` and
the mean-return-time (MRT) phase is ``Theta = phi - c h(r)`` with
``h'(r) = (1 / (D r p(r))) int_0^r s p(s) (<u> - s^2) ds``, ``p(r) = exp((r^2/2 - r^4/4) / D)``
(solve ``L^+ Theta = mean frequency`` with the backward operator; for ``D -> 0``,
``h -> ln r``, the deterministic isochron). Its level sets are the MRT isophases
``phi = const + c h(r)``: radial lines for ``c = 0`` (Schwabedal & Pikovsky 2013; Cao, Lindner &
Thomas, SIAM J. Appl. Math. 80 (2020)).
"""

from __future__ import annotations

import math

import numpy as np


def mean_r2(D: float) -> float:
    """``<r^2>`` under the stationary radial density (truncated-Gaussian closed form)."""
    if D <= 0:
        return 1.0
    s = math.sqrt(2 * D)
    a = 1 / s
    phi = math.exp(-a * a / 2) / math.sqrt(2 * math.pi)
    Phi = 0.5 * math.erfc(-a / math.sqrt(2))
    return 1 + s * phi / Phi


def mean_frequency(omega: float, c: float, D: float) -> float:
    """``<omega - c r^2>`` (rad per time unit); the mean period is ``2 pi`` over this."""
    return omega - c * mean_r2(D)


def mean_period(omega: float, c: float, D: float) -> float:
    return 2 * math.pi / mean_frequency(omega, c, D)


def mrt_shape(r, D: float, num: int = 200_001) -> np.ndarray:
    """``h(r)`` with ``h(1) = 0``: the MRT isophase through angle ``phi0`` is
    ``phi = phi0 + c h(r)``."""
    r = np.asarray(r, dtype=float)
    grid = np.linspace(1e-6, max(3.0, float(np.max(r)) + 0.1), num)
    mu = mean_r2(D)
    logp = (grid**2 / 2 - grid**4 / 4) / D
    logp -= logp.max()
    p = np.exp(logp)
    integrand = grid * p * (mu - grid**2)
    seg = (integrand[1:] + integrand[:-1]) / 2 * np.diff(grid)
    fwd = np.concatenate([[0.0], np.cumsum(seg)])
    bwd = -np.concatenate([np.cumsum(seg[::-1])[::-1], [0.0]])
    # int_0^r = -int_r^inf (the total vanishes by the choice of <u>): take the side without
    # cancellation, so that the tails (where p underflows) stay accurate.
    inner = np.where(grid < 1.0, fwd, bwd)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        dh = np.where(p > 1e-280, inner / (D * grid * p), 0.0)
    h = np.concatenate([[0.0], np.cumsum((dh[1:] + dh[:-1]) / 2 * np.diff(grid))])
    h -= np.interp(1.0, grid, h)
    return np.interp(r, grid, h)
