"""The stick-slip belt-friction oscillator (paper Sec. 4.1, Eqs. 5-9)."""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .._host import device_array
from .._models.base import AbstractOscillator, check_param, param
from .._models.options import kind_options
from .cycle import HybridCycle, hybrid_cycle
from .maps import event_phase_map
from .phase import event_phase
from .prc import hybrid_phase_response
from .report import cycle_report
from .simulate import simulate_hook
from .smoothing import STATIC_WIDTH, smooth_abs, smooth_sign, static_friction

MODES = ("event", "smooth")
#: Where the "analytic" continuation of the Stribeck term stops growing (w = side * u).
_ANALYTIC_CAP = 5.0


class BeltFriction(AbstractOscillator):
    r"""A block on a moving belt, held by a spring, with dry friction (paper Eq. 9).

    State ``y = (x, xd)``: displacement and velocity of the block (``xd = dx/dt``); the
    relative (slip) velocity is ``u = xd - v``. In slip (``u != 0``)

    $$m \ddot x = k (1 - x) + \gamma\, \mathrm{sgn}(u)\, e^{-2|u|} + \beta\, \mathrm{sgn}(u)
      - \alpha u,$$

    (Stribeck, Coulomb and viscous friction, Eqs. 5-8). The block sticks (``xd = v``) while the
    spring force is below the static limit, ``[k (1 - x)]^2 < mu^2``, and slips again when it
    reaches it (at ``x = 1 + mu / k``, since the belt drags it in +x). Arriving at ``u = 0`` with
    ``|k (1 - x)| >= mu`` it crosses through. (The paper's second line of Eq. 9, "m x'' = v",
    is read as the stick constraint ``x' = v``, ``x'' = 0``.)

    Two modes:

    - ``mode="event"`` (default): the Filippov/event-driven model above, integrated by
      [`jaxphase.find_limit_cycle`][], [`jaxphase.asymptotic_phase`][] and
      [`jaxphase.isochron_map`][] (which go to the event-driven kernels) with exact switching times (diffrax events
      located by Newton's method to solver tolerance). ``vector_field`` is then the Filippov
      field (``(v, 0)`` on the stick set), for evaluation only: integrating it with a plain ODE
      solver is wrong at the switching surface.
    - ``mode="smooth"``: ``sgn(u) -> tanh(u / eps)``, ``|u| -> sqrt(u^2 + eps^2) - eps``, plus a
      static bump that restores the static limit ``mu`` (see ``jaxphase/_nonsmooth/smoothing.py``),
      so the model is one smooth ODE that the core (`jaxphase.find_limit_cycle`,
      `jaxphase.asymptotic_phase`) handles directly. Stiff: the slip-velocity relaxation rate
      is ~``38 / eps``.

    Defaults are the paper's (m = 1, k = 1000, v = 0.1, mu = 100, alpha = -0.3, beta = -25,
    gamma = -0.3); time and length units are those of the paper (dimensionless).

    Arguments:
        m, k: mass and spring stiffness (> 0); the spring is relaxed at ``x = 1``.
        v: belt speed (> 0).
        mu: static friction limit (> the kinetic friction at zero slip, ``-(beta + gamma)``).
        alpha: viscous coefficient (Eq. 5, ``F_v = -alpha u``; the paper's -0.3 is anti-damping).
        beta, gamma: Coulomb and Stribeck coefficients (<= 0: friction opposes slip).
        mode: ``"event"`` or ``"smooth"``.
        eps: smoothing width in slip velocity (> 0; used in smooth mode only).

    Example:
        >>> model = jp.BeltFriction()                         # event mode
        >>> cyc = jp.find_limit_cycle(model)                  # a HybridCycle
        >>> float(cyc.period), float(cyc.stick_fraction)     # 1.6136..., 0.9368...
        >>> jp.asymptotic_phase(model, cyc, jnp.array([[0.5, 0.0]])).phase
        >>> smooth = jp.BeltFriction(mode="smooth", eps=1e-3)
        >>> jp.find_limit_cycle(smooth).period               # -> 1.61... as eps -> 0
    """

    m: Float[Array, ""] = eqx.field(converter=param, default=1.0)
    k: Float[Array, ""] = eqx.field(converter=param, default=1000.0)
    v: Float[Array, ""] = eqx.field(converter=param, default=0.1)
    mu: Float[Array, ""] = eqx.field(converter=param, default=100.0)
    alpha: Float[Array, ""] = eqx.field(converter=param, default=-0.3)
    beta: Float[Array, ""] = eqx.field(converter=param, default=-25.0)
    gamma: Float[Array, ""] = eqx.field(converter=param, default=-0.3)
    mode: str = eqx.field(static=True, default="event")
    eps: Float[Array, ""] = eqx.field(converter=param, default=1e-3)

    state_names: ClassVar[tuple[str, ...]] = ("x", "xd")

    def __check_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        check_param("m", self.m, lambda a: a > 0, "> 0")
        check_param("k", self.k, lambda a: a > 0, "> 0")
        check_param("v", self.v, lambda a: a > 0, "> 0 (mirror x to model a belt moving in -x)")
        check_param("alpha", self.alpha, lambda a: True, "finite")
        check_param("beta", self.beta, lambda a: a <= 0, "<= 0 (Coulomb friction opposes slip)")
        check_param("gamma", self.gamma, lambda a: a <= 0, "<= 0 (Stribeck friction opposes slip)")
        check_param("eps", self.eps, lambda a: a > 0, "> 0 (the smoothing width)")
        check_param("mu", self.mu, lambda a: a > 0, "> 0")
        kin = -(np.asarray(self.beta) + np.asarray(self.gamma)) if _concrete(self) else None
        if kin is not None and not np.asarray(self.mu) > kin:
            raise ValueError(
                f"mu must exceed the kinetic friction at zero slip -(beta + gamma) = {float(kin)} "
                f"(otherwise the stick set is not attracting), got {float(self.mu)}"
            )

    # -- friction laws ------------------------------------------------------------------------

    @property
    def kinetic_limit(self) -> Float[Array, ""]:
        """Kinetic friction magnitude at zero slip, ``-(beta + gamma)`` (25.3 by default)."""
        return -(self.beta + self.gamma)

    @property
    def x_release(self) -> Float[Array, ""]:
        """Where sticking ends: the spring force reaches ``-mu`` at ``x = 1 + mu / k``."""
        return 1.0 + self.mu / self.k

    def spring(self, x):
        return self.k * (1.0 - x)

    def slip_field(
        self, y: Float[Array, " 2"], side, continuation: str = "bounded"
    ) -> Float[Array, " 2"]:
        """The slip vector field on the side ``sgn(u) = side`` (+1 or -1) of the switching
        surface, continued smoothly across it (what event location needs). ``y`` may hold
        batches along trailing axes (``(2, N)``, ``side`` of shape ``(N,)``).

        Beyond the surface (``side * u < 0``; only trial stages of a step that straddles the
        event go there) the Stribeck term is continued by ``continuation``:

        - ``"bounded"`` (default): ``2 - exp(2 w)``, ``w = side * u``, bounded for any trial
          step, C1 at the surface (the controller's error estimate handles the kink in higher
          derivatives); used by the diffrax event path and the cycle.
        - ``"analytic"``: ``exp(-2 w)`` itself down to ``w = -5`` (held at ``e^10`` beyond, so a
          long trial step cannot overflow). A step that straddles the surface then sees no
          kink, so it passes the error test at the step size of the slip arc; used by the
          per-point landing kernel (`event_phase`), measured 110 -> 14 rejected steps per
          trajectory on the 100 x 100 map. On the side itself (``w >= 0``) both are the same
          field, so the trajectory (and the event) does not depend on the choice.
        """
        x, xd = y[0], y[1]
        u = xd - self.v
        w = side * u
        pos = w >= 0
        if continuation == "analytic":
            stribeck = jnp.exp(-2.0 * jnp.where(w > -_ANALYTIC_CAP, w, -_ANALYTIC_CAP))
        elif continuation == "bounded":
            # One exp: e = exp(-2 |w|), Stribeck e on the side and 2 - e beyond. (where, not
            # abs/maximum: their derivative at the tie w = 0 is 0 or 1/2, and the cycle's
            # Jacobians are taken exactly on the surface; each branch here is differentiated
            # as written, -2 e on both sides.)
            e = jnp.exp(-2.0 * jnp.where(pos, w, -w))
            stribeck = jnp.where(pos, e, 2.0 - e)
        else:
            raise ValueError(f"continuation must be 'bounded' or 'analytic', got {continuation!r}")
        fric = side * (self.gamma * stribeck + self.beta) - self.alpha * u
        return jnp.stack([xd, (self.spring(x) + fric) / self.m])

    def smooth_field(self, y: Float[Array, " 2"]) -> Float[Array, " 2"]:
        x, xd = y[0], y[1]
        u = xd - self.v
        eps = self.eps
        sg = smooth_sign(u, eps)
        kinetic = sg * (self.gamma * jnp.exp(-2.0 * smooth_abs(u, eps)) + self.beta)
        gap = self.mu - self.kinetic_limit * jnp.tanh(STATIC_WIDTH)
        fric = kinetic - static_friction(u, eps, gap) - self.alpha * u
        return jnp.stack([xd, (self.spring(x) + fric) / self.m])

    def filippov_field(self, y: Float[Array, " 2"]) -> Float[Array, " 2"]:
        """Eq. 9 with the stick rule: ``(v, 0)`` where ``u = 0`` and ``|k(1-x)| < mu``."""
        u = y[1] - self.v
        f = self.spring(y[0])
        side = jnp.where(u != 0, jnp.sign(u), jnp.where(f >= 0, 1.0, -1.0))
        stick = (u == 0) & (jnp.abs(f) < self.mu)
        return jnp.where(stick, jnp.stack([self.v, jnp.zeros_like(u)]), self.slip_field(y, side))

    def vector_field(self, t, y, args=None):
        if self.mode == "smooth":
            return self.smooth_field(y)
        return self.filippov_field(y)

    # -- oscillator interface -----------------------------------------------------------------

    @property
    def default_y0(self):
        # The paper's reference initial condition (Sec. 4.1.1).
        return device_array([1.0, 1.0])

    @property
    def period_hint(self):
        # One slip half-oscillation plus the stick from landing to release (linear estimate).
        return jnp.pi * jnp.sqrt(self.m / self.k) + 2 * (self.mu - self.kinetic_limit) / (
            self.k * self.v
        )

    def cycle_report(self, **kwargs) -> dict:
        """Period, omega, Floquet multipliers and stick fraction (for ``jaxphase cycle``)."""
        return cycle_report(self, **kwargs)

    # -- the kind's kernels (called by the verbs; see AbstractOscillator) ----------------------
    # In event mode the belt is a hybrid model: its cycle, phases and maps come from the
    # event-driven kernels (cycle.py, phase.py, maps.py). In smooth mode it is an ODE like any
    # other: the hooks return NotImplemented and the verbs' smooth kernels run.

    @property
    def kind(self) -> str:  # type: ignore[override]
        return "hybrid" if self.mode == "event" else "smooth"

    def _find_limit_cycle(self, **options):
        if self.mode != "event":
            return NotImplemented
        return hybrid_cycle(self, **_cycle_options(self, options))

    def _asymptotic_phase(self, cycle, y0s, **options):
        if self.mode != "event":
            return NotImplemented
        o = _phase_options(self, "asymptotic_phase", options)
        return event_phase(self, _hybrid_cycle(cycle), y0s, **_arc_settings(cycle, **o))

    def _simulate(self, y0s, ts, **options):
        return simulate_hook(self, y0s, ts, **options)  # event mode: hybrid_simulate

    def _isochron_map(self, cycle, xs, ys, **options):
        if self.mode != "event":
            return NotImplemented
        keep = ("chunk_size", "checkpoint_dir", "progress", "processes", "gather_timeout")
        o = _phase_options(self, "isochron_map", options, keep)
        maps = {k: o.pop(k) for k in keep}
        return event_phase_map(
            self, _hybrid_cycle(cycle), xs, ys, **maps, **_arc_settings(cycle, **o)
        )

    def _phase_response(self, cycle, **options):
        if self.mode != "event":
            return NotImplemented
        o = kind_options(
            self,
            "phase_response",
            options,
            uses=("method", "num_points"),
            who=_WHO,
            why={
                "args": _FIELDS,
                "devices": "the hybrid iPRC is the cycle's own adjoint solve, with nothing to "
                "shard",
            },
        )
        method = o["method"]
        if method is not None and type(method).__name__ != "AdjointPRC":
            raise ValueError(
                "phase_response of BeltFriction in event mode: only the adjoint (method=None or "
                f"AdjointPRC()) applies, got {type(method).__name__}: the other methods assume a "
                "smooth cycle. The hybrid iPRC is the adjoint with saltation matrices at the "
                "events; for finite kicks use jp.asymptotic_phase on kicked cycle states or "
                "jp.eta_response (docs/stick-slip.md)"
            )
        return hybrid_phase_response(self, _hybrid_cycle(cycle), o["num_points"])


def _hybrid_cycle(cycle):
    if not isinstance(cycle, HybridCycle):
        raise ValueError(
            "BeltFriction in event mode needs its hybrid cycle (jp.find_limit_cycle(model) with "
            f"the same model), got {type(cycle).__name__}"
        )
    return cycle


_WHO = "BeltFriction in event mode"
_FIELDS = "the model's fields are its parameters"


def _cycle_options(model, options) -> dict:
    """`find_limit_cycle`'s options -> `hybrid_cycle`'s. The hybrid cycle is the event-driven
    trajectory from the release point (every stick ends there), exact to the solver tolerance:
    no first guess (``y0``, ``period_guess``, ``transient_periods``) and no Newton iteration
    (``newton_tol``) are needed, and they are ignored."""
    o = kind_options(
        model,
        "find_limit_cycle",
        options,
        uses=("phase_condition", "num_points", "rtol", "atol", "max_steps", "throw"),
        ignores=("y0", "period_guess", "transient_periods", "newton_tol"),
        who=_WHO,
        why={
            "solver": "slip arcs are integrated with Dopri8 and their events located by "
            "Newton's method (pass rtol/atol)",
            "args": _FIELDS,
        },
    )
    # Per slip arc here (~10^2 steps each at rtol 1e-12): the verb's default (per period of
    # the smooth shooting, 200 000) stands for the hybrid kernel's default 16 384, so the
    # verb and the deprecated find_hybrid_cycle share one compiled kernel and give identical
    # cycles.
    o["max_steps"] = 16_384 if o["max_steps"] == 200_000 else int(o["max_steps"])
    return o


def _phase_options(model, verb, options, keep=()) -> dict:
    """The options of `asymptotic_phase` (or `isochron_map`) that the event-mode phase uses:
    its tolerances and limits, ``devices``, the map's ``keep``, and the kind's own ``method``
    (``"kernel"`` or ``"diffrax"``), ``t_max``, ``max_segments`` and ``escape_amplitude``."""
    return kind_options(
        model,
        verb,
        options,
        uses=("rtol", "atol", "phase_tol", "max_periods", "max_steps", "devices", *keep),
        extra=("method", "t_max", "max_segments", "escape_amplitude"),
        who=_WHO,
        why={
            "args": _FIELDS,
            "solver": "the landing kernel steps with Dopri8's tableau",
            "escape_radius": "trajectories whose slip amplitude exceeds 10 are DIVERGED (the "
            "option escape_amplitude)",
            **dict.fromkeys(
                ("axes", "base_state"), "the grid is (x, xd) (the phase plane of the belt)"
            ),
            "gradient": "the phase is exact, not differentiated",
        },
    )


def _arc_settings(
    cycle, *, rtol, atol, phase_tol, max_periods, max_steps, devices, t_max=None, **kind
):
    """`asymptotic_phase`'s settings -> `event_phase`'s (the kind's own options ``method``,
    ``max_segments`` and ``escape_amplitude`` pass through as they are).

    The phase is exact once a trajectory lands on the belt (no convergence loop), so its error
    is the slip arcs' integration error: they are integrated at ``min(rtol, phase_tol / 100)``
    (and the same for ``atol``), 1e-11 at the defaults, where phases agree with a scipy DOP853
    event loop to 1e-9 rad (tests/test_nonsmooth_landing.py). ``max_periods`` is the time
    limit (``t_max = max_periods * period``, unless ``t_max`` is given); ``max_steps`` bounds
    the steps per slip arc (the verb's default 100 000 stands for `event_phase`'s 16 384).
    """
    for name, v in (("rtol", rtol), ("atol", atol), ("phase_tol", phase_tol)):
        if not (np.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a positive number, got {v}")
    if not (int(max_steps) == max_steps and max_steps >= 1):
        raise ValueError(f"max_steps must be an integer >= 1, got {max_steps}")
    # phase_tol / 100 rounded to 15 digits: 1e-9 / 100 is 1.0000000000000001e-11 in binary,
    # and the defaults should ask for event_phase's own 1e-11 (the same compiled settings).
    arcs = float(f"{float(phase_tol) / 100:.15g}")
    return dict(
        t_max=float(max_periods) * float(cycle.period) if t_max is None else t_max,
        rtol=min(float(rtol), arcs),
        atol=min(float(atol), arcs),
        # per slip arc; the verb's default stands for event_phase's (one compiled kernel)
        max_steps=16_384 if max_steps == 100_000 else int(max_steps),
        devices=devices,
        **kind,
    )


def _concrete(model) -> bool:
    import jax

    return not any(isinstance(a, jax.core.Tracer) for a in (model.beta, model.gamma, model.mu))
