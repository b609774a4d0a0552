"""The map model kind: a discrete-time system ``y_{n+1} = F(t_n, y_n)``."""

from __future__ import annotations

from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, PyTree

from .._models.base import AbstractOscillator
from .._models.options import kind_options
from .cycle import MapCycle, _iterate, map_cycle

_NO_PHASE = (
    "{name} is a map (a discrete-time system): a map has no asymptotic phase in jaxphase "
    "({verb} is defined for flows). Use find_limit_cycle(model, ...) for its cycles and their "
    "multipliers, and model.iterate(y0, n) for orbits."
)


class AbstractMap(AbstractOscillator):
    """A map ``y_{n+1} = F(t_n, y_n)``, iterated (``t_n = t0 + n``, XPPAUT's discrete time).

    Subclasses define ``next_state(t, y, args)`` (``F``) and ``state_names``, optionally
    ``default_y0`` and ``explicit_time`` (True where ``F`` reads ``t``: `find_limit_cycle`
    then refuses it). Any state dimension ``n >= 1`` works (the logistic map is 1-D).

    The verbs treat the kind through its kernels (issue 29, docs/api.md):

    - `jaxphase.find_limit_cycle` -> `MapCycle`: a cycle of ``k`` iterates (a fixed point for
      ``k = 1``), by Newton's method on ``F^k(y) - y = 0``, with its multipliers (the
      eigenvalues of the ``k``-fold Jacobian). ``period_guess`` is ``k`` (an integer); without
      it, ``k`` is the first return of the iterates to their start after a transient of
      ``50 * transient_periods`` iterates (1000 by default), up to 64. With both ``y0`` and
      ``period_guess``, Newton starts at ``y0`` with no transient (an unstable cycle can be
      found that way, status UNSTABLE with ``throw=False``). ``newton_tol``, ``throw``,
      ``args`` apply; ``solver`` and ``phase_condition`` raise ``ValueError``; ``rtol``,
      ``atol``, ``num_points`` and ``max_steps`` do not apply (no integration). SUCCESS only for
      a converged, closed (`CLOSURE_TOL`), minimal-period cycle whose multipliers all have
      modulus below ``1 - 1e-6``; a converged cycle of a shorter period than asked is
      returned at its minimal period.
    - `asymptotic_phase`, `isochron_map`, `phase_response`: ``ValueError`` (a map has no
      asymptotic phase in jaxphase).
    - ``vector_field`` raises ``ValueError``: a map is not a flow (`jaxphase.simulate` does
      not apply; ``model.iterate(y0, n)`` is its orbit).

    Example:
        >>> class Logistic(jp.AbstractMap):
        ...     r: jnp.ndarray = eqx.field(converter=jp.param, default=3.2)
        ...     state_names = ("x",)
        ...     def next_state(self, t, y, args):
        ...         return self.r * y * (1 - y)
        >>> cycle = jp.find_limit_cycle(Logistic(), y0=[0.3], period_guess=2)
        >>> cycle.states[:, 0], cycle.multipliers     # the 2-cycle, 4 + 2 r - r^2
    """

    kind: ClassVar[str] = "map"

    def next_state(self, t, y: Float[Array, " n"], args: PyTree = None) -> Float[Array, " n"]:
        """``F(t, y)``: the state after one iterate from ``y`` at time ``t`` (an integer count
        from ``t0``)."""
        raise NotImplementedError

    def vector_field(self, t, y, args=None):
        raise ValueError(
            f"{type(self).__name__} is a map (a discrete-time system): it has no vector field; "
            "use model.next_state(t, y) for one iterate and model.iterate(y0, n) for an orbit"
        )

    @property
    def period_hint(self):
        return jnp.asarray(1.0)

    def iterate(
        self, y0: Float[ArrayLike, "*batch n"] | None = None, n: int = 100, *, t0=0.0, args=None
    ) -> Float[Array, "*batch n+1 dim"]:
        """The orbit ``y0, F(y0), ..., F^n(y0)`` (``n + 1`` states; batch axes allowed), the
        map read at ``t = t0 + k`` for iterate ``k`` (XPPAUT's discrete time)."""
        if not (isinstance(n, (int, np.integer)) and n >= 0):
            raise ValueError(f"n must be an integer >= 0, got {n!r}")
        y = jnp.asarray(self.default_y0 if y0 is None else y0, dtype=float)
        if y.ndim == 0 or y.shape[-1] != self.n:
            raise ValueError(
                f"y0 must have shape (..., {self.n}) for {type(self).__name__}, got {y.shape}"
            )
        flat = y.reshape(-1, self.n)
        t0 = jnp.asarray(float(t0))
        ys = jax.vmap(lambda z: _iterate(self, z, t0, int(n), args))(flat)
        return ys.reshape(*y.shape[:-1], int(n) + 1, self.n)

    # -- the kind's kernels (called by the verbs; see AbstractOscillator) ----------------------

    def _find_limit_cycle(self, **options) -> MapCycle:
        who = f"{type(self).__name__} (a map)"
        o = kind_options(
            self,
            "find_limit_cycle",
            options,
            uses=("y0", "period_guess", "args", "transient_periods", "newton_tol", "throw"),
            # no integration (the tolerances pass, e.g. a cycle_sweep's), and the cycle is its
            # k iterates (no num_points)
            ignores=("rtol", "atol", "num_points", "max_steps"),
            who=who,
            why={"phase_condition": "its cycle starts where Newton converged"},
        )
        # A subclass whose F reads t (the iteration count) says so with an explicit_time
        # attribute (ODEFileMap does): it is not autonomous.
        if getattr(self, "explicit_time", False):
            raise ValueError(
                f"find_limit_cycle: the map {type(self).__name__} reads the time t (the "
                "iteration count), so it is not autonomous and its cycles are not fixed "
                "points of F^k; iterate it with model.iterate(y0, n)"
            )
        return map_cycle(self, **o)

    def _asymptotic_phase(self, cycle, y0s, **options):
        raise ValueError(_NO_PHASE.format(name=type(self).__name__, verb="asymptotic_phase"))

    def _isochron_map(self, cycle, xs, ys, **options):
        raise ValueError(_NO_PHASE.format(name=type(self).__name__, verb="isochron_map"))

    def _phase_response(self, cycle, **options):
        raise ValueError(_NO_PHASE.format(name=type(self).__name__, verb="phase_response"))
