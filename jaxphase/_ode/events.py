"""XPPAUT ``global`` events: ``global sign {condition} {x=...; y=...}`` as a reset model.

``sign`` +1 fires when ``condition`` crosses zero from negative to positive, -1 from positive
to negative. The assignments are applied in order, each formula seeing the states assigned
before it, and fixed quantities at their values just before the event (both measured on
XPPAUT 8 through xpplab: ``{x=0; y=x}`` sets ``y`` to 0, and with ``z = x`` a fixed quantity,
``{x=0; y=z}`` sets ``y`` to the old ``x``). A file with a global becomes a
`ResetODEOscillator` (jaxphase/_reset).

Supported: one global, sign +1 or -1, any number of assignments to state variables, with the
condition in braces or bare (``global 1 v-1 {v=0}``). Refused with one line naming the file
and line: sign 0 (XPPAUT's "when the condition is zero"), a second global, assignments to
anything but a state (a parameter changed by an event is a different model), array targets,
and conditions, formulas or right-hand sides that use ``t`` (the reset kernels are autonomous).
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


@dataclasses.dataclass
class GlobalEvent:
    sign: int
    condition: object  # expression tree
    assignments: list  # (state name, tree)
    line: int


def _braced(text, where):
    """``{...} rest`` -> (inside, rest), braces not nested (XPPAUT's are not)."""
    end = text.find("}")
    if not text.startswith("{") or end < 0:
        raise where("syntax error in global: expected 'global sign {condition} {x=...; y=...}'")
    return text[1:end], text[end + 1 :].strip()


def parse_global(spec, line, rest, where) -> None:
    """Read ``global sign {condition} {assignments}`` into ``spec.globals``."""
    if spec.globals:
        raise where(
            f"a second global event (the first is at line {spec.globals[0].line}): models with "
            "one reset are supported",
            "global",
        )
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
    spec.globals.append(GlobalEvent(int(sign), condition, assignments, line))


def check_globals(spec) -> None:
    """Targets are state variables; nothing in the event, the reset or the right-hand side
    uses ``t``. (Names and calls in the formulas are checked with the rest of the file by
    `translate.check`.)"""
    states = [n for n, _, _ in spec.states]
    for g in spec.globals:
        for name, _ in g.assignments:
            if name not in states:
                what = "a parameter" if name in spec.params else "not a state variable"
                raise spec.error(
                    g.line,
                    f"global assigns {name!r}, {what}: only state variables can be reset",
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


def event_fn(spec):
    """``g(y, params) -> condition`` (the model's ``direction`` is the global's sign)."""
    g = spec.globals[0]
    names = [n for n, _, _ in spec.states]

    def fn(y, params):
        scope = _Scope(spec, 0.0, {n: y[i] for i, n in enumerate(names)}, params)
        return jnp.asarray(evaluate(g.condition, scope), dtype=float)

    return fn


def reset_fn(spec):
    """``R(y, params)``: the assignments in order (XPPAUT's semantics, module docstring)."""
    g = spec.globals[0]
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
