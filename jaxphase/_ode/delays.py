"""XPPAUT delays: ``delay(x, tau)``, ``@ delay=`` and initial histories ``x(0) = f(t)``.

A file with ``delay(x, tau)`` is a delay model (`ODEFileDelayOscillator`, docs/delays.md).
``x`` must be a state variable (``delay(v[j], tau)`` in an array line: each element's own);
``tau`` an expression of parameters, ``number`` constants, derived parameters and ``pi``
(constant in time: the method of steps). Each distinct ``tau`` (by its text) is one delay of
the model; ``delay(x, tau)`` reads component ``x`` of the state at ``t - tau``. A history
``x(0) = f(t)`` (``t`` and parameters) is the state for ``t < 0``; other variables keep their
initial value there (XPPAUT's default). ``@ delay=`` is the longest delay XPPAUT keeps (it
stops with "Delay negative or too large" beyond it); without one the longest delay at load is
used. Refused with one line naming file and line: ``delay`` of anything but a state variable,
a delay that reads the state or ``t``, a delay that is negative or above ``@ delay=`` at the
file's parameter values, delays in ``aux`` outputs or with a ``global`` event.
"""

from __future__ import annotations

import re

from .expr import Call, Index, Name, names_in, parse_expression, to_text, walk


def delay_calls(spec):
    """Every ``delay(...)`` call of the file: ``[(node, line, what)]``."""
    out = []
    trees = [(tr, line, f"{n}'") for n, tr, line in spec.states]
    trees += [(tr, line, n) for n, (tr, line) in spec.fixed.items()]
    trees += [(tr, line, f"aux {n}") for n, (tr, line) in spec.aux.items()]
    trees += [(tr, line, f"function {n}") for n, (_, tr, line) in spec.functions.items()]
    for g in spec.globals:
        trees.append((g.condition, g.line, "the global's condition"))
        trees += [(tr, g.line, f"the global's {n}=") for n, tr in g.assignments]
    for tree, line, what in trees:
        for node in walk(tree):
            if isinstance(node, Call) and node.name == "delay":
                out.append((node, line, what))
    return out


def _state_array(states, base) -> bool:
    return any(re.fullmatch(re.escape(base) + r"-?[0-9]+", n) for n in states)


def key(tau_tree) -> str:
    return to_text(tau_tree, 100_000)


def check_delays(spec) -> None:
    """Validate the delays and histories; sets ``spec.delays`` (``{key: (tree, line)}``, in
    file order) and ``spec.history_trees``."""
    states = {n for n, _, _ in spec.states}
    param_like = set(spec.params) | set(spec.numbers) | set(spec.derived) | {"pi"}
    spec.delays = {}
    for node, line, what in delay_calls(spec):
        if len(node.args) != 2:
            raise spec.error(
                line, f"delay takes 2 arguments (x, tau), got {len(node.args)}", "delay"
            )
        x, tau = node.args
        if not (
            (isinstance(x, Name) and x.name in states)
            or (isinstance(x, Index) and _state_array(states, x.base))
        ):
            raise spec.error(
                line,
                f"delay({to_text(x, 40)}, ...) in {what}: the first argument of delay must be a "
                "state variable",
                "delay",
            )
        bad = sorted(names_in(tau) - param_like)
        if bad or any(isinstance(n, Call) and n.name not in _PURE for n in walk(tau)):
            why = f"it reads {bad[0]!r}" if bad else "it calls a function"
            raise spec.error(
                line,
                f"delay(..., {to_text(tau, 40)}) in {what}: {why}; delays must be constant in "
                "time (parameters and numbers): state- or time-dependent delays are not supported",
                "delay",
            )
        if what.startswith("aux") or spec.globals:
            raise spec.error(
                line,
                f"delay in {what}: delays in aux outputs or with a global event are not supported",
                "delay",
            )
        spec.delays.setdefault(key(tau), (tau, line))
    spec.history_trees = {}
    for name, (text, line) in spec.history.items():
        if not spec.delays:
            raise spec.error(
                line,
                f"{name}(0)={text}: an initial function of t is the history of a delay "
                "equation, but the file has no delay(...)",
                "delay",
            )
        if name not in states:
            raise spec.error(line, f"history {name}(0)=... of {name!r}, which is not a state")

        def where(msg, construct=None, _line=line):
            return spec.error(_line, msg, construct)

        tree = parse_expression(text, where)
        bad = sorted(names_in(tree) - param_like - {"t"})
        if bad:
            raise spec.error(
                line,
                f"history {name}(0)={text}: it reads {bad[0]!r}; a history is a function of t "
                "and the parameters",
                "delay",
            )
        spec.history_trees[name] = tree


#: Built-in functions a delay or history may call (pure functions of numbers).
_PURE = {
    "exp", "ln", "log", "log10", "sqrt", "sin", "cos", "tan", "asin", "acos", "atan", "sinh",
    "cosh", "tanh", "abs", "sign", "heav", "flr", "mod", "min", "max", "atan2", "not",
}  # fmt: skip
