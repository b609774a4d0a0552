"""A model kind's share of a verb's options.

A verb hands every one of its keyword options to the model kind's hook
(`AbstractOscillator._find_limit_cycle` and the others), as ``**options``. `kind_options`
takes from them what the kind uses and refuses what it cannot honour, so a kind's hook does not
repeat the verb's keyword list: an option the kind does not use must be at the verb's default
(``VERB_OPTIONS``), else it is refused with one `ValueError` line naming the option and the
kind; an option the verb does not have (the ``**options`` of `asymptotic_phase`, another kind's
setting) is refused the same way. ``VERB_OPTIONS`` is checked against the verbs' signatures
(tests/test_kind_options.py).
"""

from __future__ import annotations

from collections.abc import Iterable

import diffrax as dfx

from .._cycle.phase_condition import MaximumOf

_PHASE = dict(
    args=None,
    solver=dfx.Dopri8(),
    rtol=1e-9,
    atol=1e-9,
    phase_tol=1e-9,
    max_periods=60,
    escape_radius=None,
    max_steps=100_000,
    devices=None,
)

#: Each verb's keyword options that reach the kinds' hooks, with the verb's defaults.
VERB_OPTIONS: dict[str, dict[str, object]] = {
    "find_limit_cycle": dict(
        y0=None,
        period_guess=None,
        phase_condition=MaximumOf(0),
        args=None,
        solver=None,
        rtol=1e-12,
        atol=1e-12,
        num_points=8192,
        max_steps=200_000,
        transient_periods=20.0,
        newton_tol=1e-10,
        throw=True,
    ),
    "asymptotic_phase": _PHASE,
    # isochron_map's own options, then asymptotic_phase's (its ``**phase_kwargs``)
    "isochron_map": dict(
        axes=(0, 1),
        base_state=None,
        chunk_size=20_000,
        checkpoint_dir=None,
        progress=True,
        processes=None,
        gather_timeout=None,
        gradient=False,
        **_PHASE,
    ),
    "phase_response": dict(method=None, num_points=256, args=None, devices=None),
    "simulate": dict(args=None, solver=None, rtol=1e-10, atol=1e-10, max_steps=1_000_000),
}


def _same(value, default) -> bool:
    """Whether ``value`` is the verb's default (one that cannot be compared, a traced array,
    counts as given)."""
    if value is default:
        return True
    if value is None or default is None:
        return False
    try:
        if isinstance(default, tuple):
            return tuple(value) == default
        return bool(value == default)
    except Exception:
        return False


def kind_options(
    model,
    verb: str,
    options: dict,
    *,
    uses: Iterable[str] = (),
    ignores: Iterable[str] = (),
    extra: Iterable[str] = (),
    who: str | None = None,
    why: dict[str, str] | None = None,
) -> dict:
    """The options of ``verb`` that the kind of ``model`` uses, after refusing the others.

    Arguments:
        options: what the verb passed (every keyword it has, or for `isochron_map` the ones
            given; a missing one stands for the verb's default).
        uses: the verb's options the kind's kernel reads: returned, with the verb's default
            where missing.
        ignores: options with no effect on this kind (a first guess where none is needed),
            dropped whatever their value; the kind documents them.
        extra: the kind's own settings (not the verb's): returned where given.
        who: the kind in words for the message (default ``"Name (a <kind> model)"``).
        why: a reason per option, appended to its refusal.

    Every other option must be at the verb's default, else a `ValueError`: ``"<verb>: <name>
    does not apply to <who>[: why]"``; a name that is neither the verb's nor the kind's:
    ``"<verb>: option <name> is not supported by <who>"``.
    """
    defaults = VERB_OPTIONS[verb]
    uses, ignores, extra = tuple(uses), set(ignores), set(extra)
    why = why or {}
    if who is None:
        who = f"{type(model).__name__} (a {getattr(model, 'kind', 'custom')} model)"
    for name, value in options.items():
        if name in uses or name in ignores or name in extra:
            continue
        if name not in defaults:
            raise ValueError(f"{verb}: option {name!r} is not supported by {who}")
        if not _same(value, defaults[name]):
            reason = f": {why[name]}" if name in why else ""
            raise ValueError(f"{verb}: {name} does not apply to {who}{reason}")
    out = {name: options.get(name, defaults.get(name)) for name in uses}
    out.update({name: options[name] for name in extra if name in options})
    return out
