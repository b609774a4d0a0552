"""XPPAUT ``global`` events: ``global sign {condition} {x=...; y=...}`` as a reset model.

``sign`` +1 fires when ``condition`` crosses zero from negative to positive, -1 from positive
to negative. The assignments are applied in order, each formula seeing the states assigned
before it, and fixed quantities at their values just before the event (both measured on
XPPAUT 8 through xpplab: ``{x=0; y=x}`` sets ``y`` to 0, and with ``z = x`` a fixed quantity,
``{x=0; y=z}`` sets ``y`` to the old ``x``). A file with a global becomes a
`ResetODEOscillator` (jaxphase/_reset).

Supported: any number of globals (several make a model with several reset events,
jaxphase/_reset/event.py: the first crossing of any fires; globals that fire at the same
instant are applied in file order, each seeing the state the previous one left, and a reset
that pushes the state across another global's condition fires that one too, as XPPAUT's
``one_flag_step``; phase zero is just after a reset of the first global), sign +1 or -1, any
number of assignments to state variables, with the condition in braces or bare (``global 1
v-1 {v=0}``). Refused with one line naming the file and line: sign 0 (XPPAUT's "when the
condition is zero"), assignments to anything but a state (a parameter changed by an event is
a different model; XPPAUT's ``out_put``, ``arret`` and ``no_interp`` are named: they write a
point, stop the run, or skip the interpolation of XPPAUT's own run, and have no meaning for
a cycle or a phase), two globals with the same sign and condition that assign the same
state (they always fire together and only the file order decides the value: a conflict),
array targets, and conditions, formulas or right-hand sides that use ``t`` (the reset
kernels are autonomous).
"""

from __future__ import annotations

import dataclasses
import re

import jax.numpy as jnp

from .expr import Name, parse_expression
from .translate import _Scope, _tree_uses_t, evaluate, time_uses

_ID = r"[A-Za-z_][A-Za-z0-9_]*"
_RE_SIGN = re.compile(r"^([-+]?\d+(?:\.\d*)?)\s*(.*)$")
_RE_ASSIGN = re.compile(rf"^({_ID})\s*=(?!=)(.*)$")
#: XPPAUT's special targets of a global's assignment (flags.c), with what they do.
_XPP_SPECIAL = {
    "out_put": "writes a point to the output",
    "arret": "halts the integration",
    "no_interp": "skips the event-time interpolation",
}


@dataclasses.dataclass
class GlobalEvent:
    sign: int
    condition: object  # expression tree
    assignments: list  # (state name, tree)
    line: int
    text: str = ""  # the condition, lower case without spaces (to find conflicting globals)


def _braced(text, where):
    """``{...} rest`` -> (inside, rest), braces not nested (XPPAUT's are not)."""
    end = text.find("}")
    if not text.startswith("{") or end < 0:
        raise where("syntax error in global: expected 'global sign {condition} {x=...; y=...}'")
    return text[1:end], text[end + 1 :].strip()


def parse_global(spec, line, rest, where) -> None:
    """Read ``global sign {condition} {assignments}`` into ``spec.globals``."""
    m = _RE_SIGN.match(rest.strip())
    if not m:
        raise where("syntax error in global: expected a sign (+1 or -1) first", "global")
    sign_text, body = m.group(1), m.group(2).strip()
    sign = float(sign_text)
    if sign == 0:
        raise where(
            "global with sign 0 (an event where the condition is zero, without a direction) is "
            "not supported: use +1 (crossing upwards) or -1 (downwards)",
            "global",
        )
    if sign not in (1.0, -1.0):
        raise where(f"global sign must be 1, -1 or 0, got {sign_text}", "global")
    if body.startswith("{"):
        cond_text, body = _braced(body, where)
    else:
        k = body.find("{")
        if k < 0:
            raise where("syntax error in global: no {assignments}", "global")
        cond_text, body = body[:k], body[k:]
    assign_text, tail = _braced(body, where)
    if tail:
        raise where(f"syntax error in global: unexpected {tail[:40]!r} after the assignments")
    if not cond_text.strip():
        raise where("syntax error in global: empty condition", "global")
    condition = parse_expression(cond_text, where)
    assignments = []
    for item in assign_text.split(";"):
        item = item.strip()
        if not item:
            continue
        if "[" in item.split("=", 1)[0]:
            raise where("array assignments in a global (x[1..n]=...) are not supported", "array")
        a = _RE_ASSIGN.match(item)
        if not a:
            raise where(f"syntax error in global: expected name=formula, got {item[:40]!r}")
        assignments.append((a.group(1).lower(), parse_expression(a.group(2), where)))
    if not assignments:
        raise where("a global without assignments changes nothing", "global")
    text = re.sub(r"\s+", "", cond_text).lower()
    spec.globals.append(GlobalEvent(int(sign), condition, assignments, line, text))


def check_globals(spec) -> None:
    """Targets are state variables; nothing in the event, the reset or the right-hand side
    uses ``t``. (Names and calls in the formulas are checked with the rest of the file by
    `translate.check`.)"""
    states = [n for n, _, _ in spec.states]
    for i, g in enumerate(spec.globals):
        special = list(dict.fromkeys(n for n, _ in g.assignments if n in _XPP_SPECIAL))
        special = [n for n in special if n not in states]
        if special:
            what = "; ".join(f"{n!r} {_XPP_SPECIAL[n]}" for n in special)
            raise spec.error(
                g.line,
                f"global assigns XPPAUT's {' and '.join(map(repr, special))} ({what} of "
                "XPPAUT's own run): not supported (a reset model's events may assign states only)",
                "global",
            )
        for name, _ in g.assignments:
            if name not in states:
                what = "a parameter" if name in spec.params else "not a state variable"
                raise spec.error(
                    g.line,
                    f"global assigns {name!r}, {what}: only state variables can be reset",
                    "global",
                )
        for h in spec.globals[:i]:
            same = sorted({n for n, _ in g.assignments} & {n for n, _ in h.assignments})
            if h.sign == g.sign and h.text == g.text and same:
                raise spec.error(
                    g.line,
                    f"global conflicts with the global at line {h.line}: the same sign and "
                    f"condition, and both assign {same[0]!r} (they always fire together, so "
                    "only the file order would decide its value): merge them into one",
                    "global",
                )
        uses = _time_uses(spec)
        trees = [g.condition] + [tr for _, tr in g.assignments] + [tr for _, tr, _ in spec.states]
        if any(_tree_uses_t(tr, set(), uses) for tr in trees):
            raise spec.error(
                g.line,
                "a model with a global event whose condition, assignments or right-hand side "
                "use t is not autonomous: not supported",
                "global",
            )


def _time_uses(spec) -> dict:
    return time_uses(spec)


def _event_fn(spec, g):
    names = [n for n, _, _ in spec.states]

    def fn(y, params):
        scope = _Scope(spec, 0.0, {n: y[i] for i, n in enumerate(names)}, params)
        return jnp.asarray(evaluate(g.condition, scope), dtype=float)

    return fn


def _reset_fn(spec, g):
    names = [n for n, _, _ in spec.states]

    def fn(y, params):
        scope = _Scope(spec, 0.0, {n: y[i] for i, n in enumerate(names)}, params)
        # Fixed quantities and derived parameters at their pre-event values, computed now so
        # that no later assignment changes them.
        for name in list(spec.fixed) + list(spec.derived):
            evaluate(Name(name), scope)
        for name, tree in g.assignments:
            scope.values[name] = evaluate(tree, scope)
        out = [jnp.asarray(scope.values[n], dtype=float) for n in names]
        return jnp.stack(jnp.broadcast_arrays(*out))

    return fn


def _one_or_tuple(items):
    return items[0] if len(items) == 1 else tuple(items)


def event_fn(spec):
    """``g(y, params) -> condition`` (the model's ``direction`` is the global's sign); a tuple,
    one per global in file order, for several."""
    return _one_or_tuple([_event_fn(spec, g) for g in spec.globals])


def reset_fn(spec):
    """``R(y, params)``: the assignments in order (XPPAUT's semantics, module docstring); a
    tuple, one per global in file order, for several."""
    return _one_or_tuple([_reset_fn(spec, g) for g in spec.globals])


def directions(spec):
    """The globals' signs (one int, or a tuple for several)."""
    return _one_or_tuple([g.sign for g in spec.globals])
