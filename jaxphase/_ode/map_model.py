"""`ODEFileMap`: an XPPAUT .ode file that XPPAUT iterates as a map.

XPPAUT iterates a file as a map ``x_{n+1} = rhs(t_n, x_n)`` when it has ``@ meth=discrete``
(or ``meth=disc``, any spelling starting with ``d``) or any equation written ``x(t+1) = ...``
(which makes the whole file discrete whatever ``meth`` says; measured with xpplab). Then each
``x' = rhs`` line also means ``x(n+1) = rhs``, the step is 1 whatever ``dt`` says, and ``t`` is
the iteration count ``t0 + n``. `load_ode` returns such a file as an `ODEFileMap` (kind
``"map"``, `jaxphase.AbstractMap`).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._map.base import AbstractMap
from .._models.base import check_param, param
from .file_fields import _ODEFileFields


class ODEFileMap(_ODEFileFields, AbstractMap):
    """A map read from an XPPAUT .ode file (final): ``x_{n+1} = F(t_n, x_n)``, ``F`` the
    file's right-hand sides, ``t_n = t0 + n`` (``@ t0``, default 0).

    Attributes are those of `ODEFileOscillator` (``params``, ``state_names``, ``default_y0``,
    ``source``, ``aux_names``, ``options``, ``sets``, ``notes``, ``explicit_time``: whether
    ``F`` reads ``t``, the iteration count, in which case `find_limit_cycle` refuses it). One
    state variable is allowed.

    Example:
        >>> m = jp.load_ode("x' = r*x*(1-x)\\npar r=3.2\\ninit x=.3\\n@ meth=discrete\\ndone\\n")
        >>> jp.find_limit_cycle(m, period_guess=2).states   # the 2-cycle of the logistic map
        >>> m.iterate(n=10)                                 # (11, 1)
    """

    fn: object = eqx.field(static=True)
    params: dict
    y0: Float[Array, " n"]
    names: tuple[str, ...] = eqx.field(static=True)
    t0: float = eqx.field(static=True)

    def __init__(
        self,
        fn,
        params,
        *,
        y0,
        names,
        source,
        aux_names=(),
        aux_function=None,
        options=(),
        sets=(),
        notes=(),
        explicit_time=False,
        t0=0.0,
    ):
        self.fn = fn
        self.params = {k: param(v) for k, v in params.items()}
        y0 = param(y0)
        check_param("y0", y0, lambda v: True, "finite")
        self.y0 = y0
        self.names = tuple(names)
        self._init_file(source, aux_names, aux_function, options, sets, notes, explicit_time)
        self.t0 = float(t0)

    @property
    def state_names(self) -> tuple[str, ...]:  # type: ignore[override]
        return self.names

    @property
    def default_y0(self):
        return self.y0

    @property
    def xpp_method(self) -> str:
        return "discrete"

    def next_state(self, t, y, args=None):
        return jnp.asarray(self.fn(t, y, self.params), dtype=y.dtype)

    def iterate(self, y0=None, n: int = 100, *, t0=None, args=None):
        """The orbit ``y0, F(y0), ..., F^n(y0)`` from the file's ``t0`` (see
        `AbstractMap.iterate`)."""
        return super().iterate(y0, n, t0=self.t0 if t0 is None else t0, args=args)


def map_model(spec, params, *, y0, options, file):
    """The `ODEFileMap` of a parsed, checked spec that XPPAUT iterates (``load_ode``)."""
    from .translate import aux_fn, explicit_time, vector_field_fn

    first = (spec.map_lines or [None])[0]
    if spec.wieners:
        raise spec.error(
            spec.wieners[0][1],
            "wiener noise in a map (XPPAUT iterates the file: @ meth=discrete or x(t+1)=) is "
            "not supported",
            "wiener",
        )
    if spec.globals:
        raise spec.error(
            spec.globals[0].line,
            "a global event in a map (XPPAUT iterates the file) is not supported",
            "global",
        )
    try:
        t0 = float(options.get("t0", 0.0))
    except ValueError:
        raise spec.error(
            spec.option_lines.get("t0"), f"@ t0 must be a number, got {options['t0']!r}"
        ) from None
    notes = list(spec.notes)
    if first is not None and options.get("meth") not in (None, "discrete"):
        notes.append(
            f"x(t+1)= at line {first} makes the file a map (XPPAUT iterates it whatever "
            f"meth={options['meth']} says)"
        )
    return ODEFileMap(
        vector_field_fn(spec),
        params,
        y0=y0,
        names=[n for n, _, _ in spec.states],
        source=file,
        aux_names=tuple(spec.aux),
        aux_function=aux_fn(spec) if spec.aux else None,
        options=tuple(sorted({**options, "meth": "discrete"}.items())),
        sets=tuple(spec.sets),
        notes=tuple(notes),
        explicit_time=explicit_time(spec),
        t0=t0,
    )
