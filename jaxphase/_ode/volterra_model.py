"""`ODEFileVolterraOscillator`: an XPPAUT .ode file with ``int{...}``, as a Volterra model."""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp

from .._models.base import check_param, param
from .._volterra.base import AbstractVolterraOscillator
from .errors import ODEFileError
from .file_fields import _ODEFileFields
from .translate import _Scope, evaluate, vector_field_fn
from .volterra import T_PRIME, kernel_label


class ODEFileVolterraOscillator(_ODEFileFields, AbstractVolterraOscillator):
    """A Volterra model read from an XPPAUT .ode file with ``int{...}`` (final).

    Made by [`jaxphase.load_ode`][]: the file's states in file order, the integral equations
    (``u(t) = ...``, ``volt u = ...``) marked in ``integral_equations``, one integral per
    ``int{...}`` of the file (``kernel_names``, in file order, with ``singular_exponents`` their
    ``q``), ``volterra_step`` the file's ``@ dt`` (XPPAUT's 0.05 without one). ``default_y0`` is
    the file's ``init`` (as XPPAUT reports it: its integral-equation components are solved from
    the equation when a run starts). The other attributes are those of `ODEFileOscillator`
    (``source``, ``aux_names``, ``options``, ``sets``, ``notes``, ``explicit_time``).

    Example:
        >>> model = jp.load_ode("voltex1.ode")   # u(t) = f(t) + int{(t-t')*exp(t'-t)*u}
        >>> sim = jp.simulate(model, model.default_y0, 10.0, num_samples=201)   # u = sin t
    """

    params: dict
    y0: jax.Array
    hint: jax.Array
    names: tuple[str, ...] = eqx.field(static=True)
    eq_kinds: tuple[bool, ...] = eqx.field(static=True)
    mus: tuple[float, ...] = eqx.field(static=True)
    kernel_names: tuple[str, ...] = eqx.field(static=True)
    step: float = eqx.field(static=True)
    field_fn: Callable = eqx.field(static=True)
    integrand_fn: Callable = eqx.field(static=True)
    factor_fn: Callable = eqx.field(static=True)

    def __init__(
        self,
        spec,
        params,
        *,
        y0,
        step,
        period_hint,
        aux_names=(),
        aux_function=None,
        options=(),
        sets=(),
        notes=(),
        explicit_time=True,
    ):
        self.params = {k: param(v) for k, v in params.items()}
        self.y0 = param(y0)
        check_param("y0", self.y0, lambda v: True, "finite")
        self.hint = param(period_hint)
        self.names = tuple(n for n, _, _ in spec.states)
        self.eq_kinds = tuple(n in spec.integral_eqs for n in self.names)
        self.mus = tuple(float(k.mu) for k in spec.kernels)
        self.kernel_names = tuple(kernel_label(k) for k in spec.kernels)
        self.step = float(step)
        self.field_fn = vector_field_fn(spec)
        self.integrand_fn = _Integrand(spec)
        self.factor_fn = _Factor(spec)
        self._init_file(spec.file, aux_names, aux_function, options, sets, notes, explicit_time)

    @property
    def state_names(self):  # type: ignore[override]
        return self.names

    @property
    def integral_equations(self):  # type: ignore[override]
        return self.eq_kinds

    @property
    def singular_exponents(self):  # type: ignore[override]
        return self.mus

    @property
    def volterra_step(self):  # type: ignore[override]
        return self.step

    @property
    def default_y0(self):
        return self.y0

    @property
    def period_hint(self):
        return self.hint

    @property
    def xpp_method(self) -> str:
        """XPPAUT's integration method for the file (it uses its Volterra solver for any file
        with ``int{...}``)."""
        return "volterra"

    def volterra_field(self, t, y, integrals, args=None):
        return self.field_fn(t, y, self.params, kernels=integrals)

    def integrand(self, t, s, y_s, args=None):
        return self.integrand_fn(t, s, y_s, self.params)

    def kernel_factor(self, lag, args=None):
        return self.factor_fn(lag, self.params)


class _Integrand:
    """``g(t, s, y_s, params) -> (m,)``: each integrand with ``t`` the current time, ``t'`` = s
    and the state (and fixed quantities, evaluated at ``s``) at ``s``. Hashable by identity (a
    static field)."""

    def __init__(self, spec):
        self.spec = spec

    def __call__(self, t, s, y_s, params):
        # Fixed quantities are evaluated in the scope of time s (XPPAUT stores them with the
        # state at each point); the integrand's own t is the current time (an env name).
        scope = _Scope(self.spec, s, {}, params, y=y_s)
        env = {"t": t, T_PRIME: s}
        out = [
            jnp.asarray(evaluate(k.body, scope, env=env), dtype=float) for k in self.spec.kernels
        ]
        return jnp.stack(jnp.broadcast_arrays(*out))


class _Factor:
    """``K(lag, params) -> (m,)``: each convolution kernel at the lag (1 for ``int{expr}``)."""

    def __init__(self, spec):
        self.spec = spec

    def __call__(self, lag, params):
        scope = _Scope(self.spec, lag, {}, params)
        out = [
            jnp.asarray(1.0 if k.factor is None else evaluate(k.factor, scope), dtype=float)
            for k in self.spec.kernels
        ]
        return jnp.stack(jnp.broadcast_arrays(*out))


def volterra_model(spec, params, y0, period_hint, option_dict, **common):
    """The `ODEFileVolterraOscillator` of a checked spec (load_ode's last step for a file with
    ``int{...}``)."""
    text = option_dict.get("dt")
    step = 0.05  # XPPAUT's DELTA_T
    if text is not None:
        try:
            step = float(text)
        except ValueError:
            step = float("nan")
        if not (step > 0 and step < float("inf")):
            raise ODEFileError(
                spec.file,
                spec.option_lines.get("dt"),
                f"@ dt must be a positive number (the Volterra step), got {text!r}",
                "volterra",
            )
    notes = list(common.pop("notes"))
    try:
        t0 = float(option_dict.get("t0", 0.0))
    except ValueError:
        t0 = 0.0
    if t0 != 0.0:
        notes.append(
            "@ t0 is not 0: XPPAUT tabulates a kernel K of int{K#u} at T0 + lag; jaxphase at the lag"
        )
    notes.append(
        "the integrals run over the whole run (XPPAUT keeps its last MaxPoints = 4000 points, "
        "@ vmaxpts)"
    )
    return ODEFileVolterraOscillator(
        spec, params, y0=y0, step=step, period_hint=period_hint, notes=tuple(notes), **common
    )
