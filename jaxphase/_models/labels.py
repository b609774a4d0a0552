"""Plain-text labels of models, for titles, legends and saved metadata."""

from __future__ import annotations

import numpy as np


def _scalars(params) -> dict[str, float]:
    """The concrete scalar parameters of ``params`` (a dict, possibly nested), as floats."""
    out = {}
    if not isinstance(params, dict):
        return out
    for k, v in params.items():
        if isinstance(v, dict):
            out.update({f"{k}.{a}": b for a, b in _scalars(v).items()})
            continue
        try:
            a = np.asarray(v)
        except Exception:  # a tracer: not concrete, not shown
            continue
        if a.ndim == 0 and np.issubdtype(a.dtype, np.number):
            out[k] = float(a)
    return out


def model_parameters_float(model) -> dict[str, float]:
    """A model's scalar parameters as floats (an `ODEOscillator`'s ``params`` dict included)."""
    params = model.parameters()
    if set(params) == {"params"}:  # ODEOscillator: its user pytree
        return _scalars(params["params"])
    return {k: v for k, v in params.items() if isinstance(v, float)}


def model_label(model) -> str:
    """``VanDerPol(mu=2)``: the class and its scalar parameters (an `ODEOscillator` also names
    its function: ``ODEOscillator(hopf, w=2)``)."""
    parts = []
    fn = getattr(model, "fn", None)
    if fn is not None:
        parts.append(getattr(fn, "__name__", "fn"))
    params = model_parameters_float(model)
    if getattr(model, "mode", None) == "event":
        params.pop("eps", None)  # the smoothing width: unused in event mode, not a parameter
    parts += [f"{k}={v:g}" for k, v in params.items()]
    return f"{type(model).__name__}(" + ", ".join(parts) + ")"


def state_units(model) -> list[str] | None:
    """The model's ``state_units`` (one per state; ``"1"`` is dimensionless), or None."""
    units = getattr(model, "state_units", None)
    return [str(u) for u in units] if units is not None else None


def axis_label(name: str, unit: str | None) -> str:
    """``V [mV]``: a quantity's name with its unit; ``x (dimensionless)`` for a dimensionless one
    (unit ``"1"``); just the name where the unit is not known (``None``)."""
    if unit is None or unit == "":
        return str(name)
    if unit == "1":
        return f"{name} (dimensionless)"
    return f"{name} [{unit}]"
