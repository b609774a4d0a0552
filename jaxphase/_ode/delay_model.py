"""`ODEFileDelayOscillator`: an XPPAUT .ode file with ``delay(x, tau)``, as a delay model."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._delay.models import DelayODEOscillator
from .errors import ODEFileError
from .expr import to_text
from .file_fields import _ODEFileFields
from .parser import STIFF_METHODS
from .translate import _Scope, evaluate, vector_field_fn


class ODEFileDelayOscillator(_ODEFileFields, DelayODEOscillator):
    """A delay model read from an XPPAUT .ode file with ``delay(x, tau)`` (final).

    Made by [`jaxphase.load_ode`][]: a `DelayODEOscillator` whose delays are the file's
    distinct ``tau`` expressions (``delay_names``, in file order), whose history is the file's
    ``x(0) = f(t)`` where given and the initial value elsewhere, and whose ``max_delay`` is the
    file's ``@ delay=`` (docs/delays.md). The other attributes are those of
    `ODEFileOscillator` (``source``, ``aux_names``, ``options``, ``sets``, ``notes``;
    ``explicit_time``). One state variable is allowed (``dlog.ode``).

    Example:
        >>> model = jp.load_ode("dlog.ode")        # x' = a x (1 - x(t - tau))
        >>> jp.find_limit_cycle(model).period      # 4.4027 at a = 2, tau = 1
    """

    delay_names: tuple[str, ...] = eqx.field(static=True)

    def __init__(
        self,
        fn,
        delays,
        params,
        *,
        y0,
        history,
        max_delay,
        period_hint,
        names,
        source,
        delay_names=(),
        aux_names=(),
        aux_function=None,
        options=(),
        sets=(),
        notes=(),
        explicit_time=False,
    ):
        DelayODEOscillator.__init__(
            self,
            fn,
            delays,
            params,
            y0=y0,
            history=history,
            max_delay=max_delay,
            period_hint=period_hint,
            names=names,
        )
        self._init_file(source, aux_names, aux_function, options, sets, notes, explicit_time)
        self.delay_names = tuple(delay_names)

    @property
    def stiff(self) -> bool:
        """Whether the file asks XPPAUT for a stiff method (informational: delay models are
        integrated by RK4 steps)."""
        return self.xpp_method in STIFF_METHODS


def delay_model(spec, params, y0, y0_given, period_hint, option_dict, **common):
    """The `ODEFileDelayOscillator` of a checked spec (load_ode's last step for a file with
    delays). ``y0_given``: whether ``y0`` came from the caller (else a variable with a history
    and no ``init`` starts at its history's value at 0, as XPPAUT)."""
    file = spec.file
    text = option_dict.get("delay")
    notes = list(common.pop("notes"))
    if text is None:
        values = np.asarray(delays_fn(spec)({k: np.float64(v) for k, v in params.items()}))
        max_delay = float(np.max(values))
        notes.append(
            f"no @ delay=: the maximal delay (the history kept) is the longest delay at load, "
            f"{max_delay:g}; a parameter change beyond it gives NaN"
        )
    else:
        try:
            max_delay = float(text)
        except ValueError:
            max_delay = float("nan")
        if not (np.isfinite(max_delay) and max_delay > 0):
            raise ODEFileError(
                file,
                spec.option_lines.get("delay"),
                f"@ delay must be a positive number (the maximal delay), got {text!r}",
                "delay",
            )
    check_values(spec, params, max_delay)
    history = history_fn(spec)
    names = [n for n, _, _ in spec.states]
    y0 = np.asarray(y0, dtype=float)
    if history is not None and not y0_given:
        at0 = np.asarray(
            history(0.0, jnp.asarray(y0), {k: jnp.asarray(v) for k, v in params.items()})
        )
        for i, n in enumerate(names):
            if n in spec.history_trees and n not in spec.init:
                y0[i] = at0[i]
    if history is not None:
        # the history must be finite where the buffer reaches (sampled on [-max_delay, 0])
        ts = np.linspace(-max_delay, 0.0, 65)
        p = {k: jnp.asarray(v) for k, v in params.items()}
        vals = np.asarray(jax.vmap(lambda t: history(t, jnp.asarray(y0), p))(jnp.asarray(ts)))
        for i, n in enumerate(names):
            if n in spec.history_trees and not np.all(np.isfinite(vals[:, i])):
                bad = ts[~np.isfinite(vals[:, i])][0]
                raise ODEFileError(
                    file,
                    spec.history[n][1],
                    f"history {n}(0)={spec.history[n][0]} is not finite at t = {bad:g} (in "
                    f"[-{max_delay:g}, 0], the history the delays read)",
                    "delay",
                )
    field = vector_field_fn(spec)

    def fn(t, y, y_lagged, p):
        return field(t, y, p, lagged=y_lagged)

    return ODEFileDelayOscillator(
        fn,
        delays_fn(spec),
        params,
        y0=y0,
        history=history,
        max_delay=max_delay,
        period_hint=period_hint,
        names=names,
        source=file,
        delay_names=tuple(to_text(tree, 60) for tree, _ in spec.delays.values()),
        notes=tuple(notes),
        **common,
    )


# -- the delays and histories of a checked spec (delays.py) -----------------------------------


def delay_values(spec, params):
    """The delays at the parameter values ``params`` (``(d,)``, the order of ``spec.delays``)."""
    scope = _Scope(spec, 0.0, {}, params)
    return jnp.stack(
        [jnp.asarray(evaluate(tree, scope), dtype=float) for tree, _ in spec.delays.values()]
    )


def check_values(spec, params, max_delay) -> None:
    """At load: each delay in ``[0, max_delay]`` at the file's (or overridden) parameters."""
    values = np.asarray(delay_values(spec, {k: np.float64(v) for k, v in params.items()}))
    for v, (tree, line) in zip(values, spec.delays.values()):
        text = to_text(tree, 40)
        if not np.isfinite(v) or v < 0:
            raise spec.error(line, f"delay {text} = {v} is negative (or not finite)", "delay")
        if v > max_delay:
            raise spec.error(
                line,
                f"delay {text} = {v} is above the maximal delay {max_delay} (@ delay=)",
                "delay",
            )


def delays_fn(spec):
    return lambda params: delay_values(spec, params)


def history_fn(spec):
    """``history(t, y0, params) -> (n,)``: the file's ``x(0) = f(t)`` where given, else the
    initial value (constant)."""
    names = [n for n, _, _ in spec.states]
    trees = dict(spec.history_trees)
    if not trees:
        return None

    def fn(t, y0, params):
        scope = _Scope(spec, t, {}, params)
        out = []
        for i, n in enumerate(names):
            if n in trees:
                out.append(jnp.asarray(evaluate(trees[n], scope, env={"t": t}), dtype=float))
            else:
                out.append(y0[i])
        return jnp.stack(out)

    return fn
