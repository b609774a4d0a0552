"""XPPAUT Volterra integrals: ``int{K#u}``, ``int[q]{K#u}``, ``int{expr}``, ``u(t) = ...``, ``volt``.

Read as XPPAUT 8 reads them (form_ode.c, parserslow.c ``add_kernel``, volterra2.c):

- ``int{K#u}`` (split at the last ``#``): the convolution ``int_t0^t K(t - t') u(t') dt'``.
  ``K`` is an expression in ``t`` and parameters, evaluated at the lag ``t - t'`` (XPPAUT
  tabulates it at ``T0 + j dt``, the same where ``T0 = 0``); ``u`` is an expression of the
  state (and fixed quantities) at ``t'``.
- ``int{expr}``: ``int_t0^t expr dt'`` with ``expr`` a function of ``t`` (the current time),
  ``t'`` (the integration variable) and the state at ``t'`` (XPPAUT's ``K(t, t', u(t'))``).
- ``int[q]{...}``: the same with the weakly singular factor ``(t - t')^-q``, ``0 <= q < 1``
  (a number literal).
- ``u(t) = f(t) + ... int{...}`` and ``volt u = ...``: ``u`` is an integral equation (its value,
  not its derivative, is the right-hand side); an integral in an ODE's right-hand side or in a
  fixed quantity makes an integro-differential equation.

Fixed quantities inside an integrand are evaluated at ``t'`` on the state at ``t'`` (XPPAUT
stores them with the state at each point). Each ``int{...}`` becomes a placeholder name
(``__int0``, ...) in the expression that holds it: its value, the integral at the current time,
is an input of the model's `volterra_field` (a `jaxphase.ODEFileVolterraOscillator`, solved by
jaxphase/_volterra/solve.py).

Refused, with file:line: a ``q`` that is not a number in ``[0, 1)``; a kernel ``K`` that reads
the state (XPPAUT tabulates it once, from the initial state); nested integrals, integrals in
``aux`` outputs, user functions, globals or array lines; an integrand that reads a quantity
holding an integral (its history is not kept); integrals together with ``delay``, ``wiener``,
DAEs, ``global`` events, maps or ``special`` operators.
"""

from __future__ import annotations

import dataclasses
import re

from .expr import Call, names_in, parse_expression, to_text, walk

_RE_INT = re.compile(r"\bint\s*(\[[^\]\[{}]*\])?\s*\{", re.IGNORECASE)
_RE_TPRIME = re.compile(r"\bt\s*'", re.IGNORECASE)
#: The integration variable t' inside an integrand (a name no file can declare: see `extract`).
T_PRIME = "__tp"
_RESERVED = re.compile(r"__(int\d|tp\b)", re.IGNORECASE)
#: XPPAUT's MAXKER: the most int{...} a file may hold.
MAX_KERNELS = 50


@dataclasses.dataclass
class Kernel:
    """One ``int[q]{K#u}`` of a file."""

    name: str  # the placeholder, __int<k>
    mu: float  # q: the weakly singular factor (t - t')^-q
    factor: object  # K's tree (a function of the lag t), or None for int{expr}
    body: object  # the integrand's tree (t, t', the state at t')
    line: int
    text: str  # the source text, for messages


def _spans(s: str):
    """``[(start, open_brace, end)]`` of each top-level ``int[...]{...}`` in ``s`` (``end``
    past the matching ``}``; ``None`` where the brace is not closed)."""
    out, pos = [], 0
    while True:
        m = _RE_INT.search(s, pos)
        if m is None:
            return out
        depth, i = 0, m.end() - 1
        while i < len(s):
            if s[i] == "{":
                depth += 1
            elif s[i] == "}":
                depth -= 1
                if depth == 0:
                    break
            i += 1
        if i >= len(s):
            out.append((m.start(), m.end() - 1, None))
            return out
        out.append((m.start(), m.end() - 1, i + 1))
        pos = i + 1


def strip_comment(s: str) -> str:
    """``s`` up to its first ``#`` outside an ``int{...}`` (there ``#`` separates the kernel)."""
    spans = [(a, b) for a, _, b in _spans(s) if b is not None]
    for i, c in enumerate(s):
        if c == "#" and not any(a <= i < b for a, b in spans):
            return s[:i]
    return s


def has_integral(s: str) -> bool:
    return _RE_INT.search(s) is not None


def extract(spec, line: int, s: str, where) -> str:
    """``s`` with each ``int[q]{...}`` replaced by a placeholder name; the kernels are added
    to ``spec.kernels``."""
    spans = _spans(s)
    if not spans:
        return s
    if _RESERVED.search(s):
        raise where(
            "names starting with __int or __tp are reserved (Volterra placeholders)", "volterra"
        )
    out, pos = [], 0
    for start, brace, end in spans:
        if end is None:
            raise where("int{...} without a closing '}'", "volterra")
        head = s[start:brace]
        inner = s[brace + 1 : end - 1]
        text = s[start:end]
        mu = 0.0
        m = re.search(r"\[([^\]]*)\]", head)
        if m is not None:
            q = m.group(1).strip()
            try:
                mu = float(q)
            except ValueError:
                mu = float("nan")
            if not re.fullmatch(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?", q) or not (
                0.0 <= mu < 1.0
            ):
                raise where(
                    f"{_short(text)}: the exponent q of int[q]{{...}} must be a number in "
                    f"[0, 1) (the factor (t-t')^-q), got {q!r}",
                    "volterra",
                )
        if has_integral(inner):
            raise where(f"{_short(text)}: nested integrals are not supported", "volterra")
        hash_at = inner.rfind("#")  # XPPAUT splits at the last '#'
        if hash_at >= 0 and (not inner[:hash_at].strip() or not inner[hash_at + 1 :].strip()):
            raise where(f"{_short(text)}: '#' needs a kernel on each side (K#u)", "volterra")
        if hash_at > 0:
            ktext, btext = inner[:hash_at], inner[hash_at + 1 :]
            if _RE_TPRIME.search(ktext):
                raise where(
                    f"{_short(text)}: the kernel K of int{{K#u}} is a function of the lag t; "
                    "t' is not defined there",
                    "volterra",
                )
            factor = parse_expression(ktext, where)
        else:
            factor, btext = None, inner
        if not btext.strip():
            raise where(f"{_short(text)}: empty integrand", "volterra")
        body = parse_expression(_RE_TPRIME.sub(T_PRIME, btext), where)
        if len(spec.kernels) >= MAX_KERNELS:
            raise where(
                f"more than {MAX_KERNELS} integrals int{{...}} (XPPAUT allows {MAX_KERNELS})",
                "volterra",
            )
        name = f"__int{len(spec.kernels)}"
        spec.kernels.append(Kernel(name, mu, factor, body, line, text))
        out.append(s[pos:start] + " " + name + " ")
        pos = end
    out.append(s[pos:])
    return "".join(out)


def _short(s: str, n: int = 40) -> str:
    return s if len(s) <= n else s[: n - 3] + "..."


# -- checks (after the parse; translate.check calls it first) ---------------------------------


def _closure(spec, tree) -> set:
    """Every name ``tree`` reaches through fixed quantities and user functions (without
    recursion; the functions' own arguments excluded)."""
    seen, out, todo = set(), set(), [(tree, frozenset())]
    while todo:
        node, local = todo.pop()
        for sub in walk(node):
            if isinstance(sub, Call) and sub.name in spec.functions and sub.name not in seen:
                seen.add(sub.name)
                args, ftree, _ = spec.functions[sub.name]
                todo.append((ftree, frozenset(args)))
        for name in names_in(node) - local:
            out.add(name)
            if name in spec.fixed and name not in seen:
                seen.add(name)
                todo.append((spec.fixed[name][0], frozenset()))
    return out


def check_volterra(spec) -> None:
    """Where the placeholders may appear, what the kernels read, and which constructs mix."""
    if not spec.kernels:
        for name, line in spec.integral_eqs.items():
            raise spec.error(
                line, f"volt {name} = ...: an integral equation without int{{...}}", "volterra"
            )
        return
    first = spec.kernels[0]
    other = [
        ("delay(...)", _delay_line(spec)),
        ("wiener noise", spec.wieners[0][1] if spec.wieners else None),
        ("a DAE (0 = ..., solv)", spec.constraints[0][1] if spec.constraints else None),
        ("a DAE (0 = ..., solv)", next(iter(spec.algebraic.values()), (None, None))[1]),
        ("a global event", spec.globals[0].line if spec.globals else None),
        ("a map (x(t+1)=)", spec.map_lines[0] if spec.map_lines else None),
        ("special operators", next((s.line for s in spec.specials.values()), None)),
    ]
    if spec.options.get("meth") == "discrete":
        other.append(("a map (@ meth=discrete)", spec.option_lines.get("meth")))
    for what, line in other:
        if line is not None:
            raise spec.error(
                line,
                f"a Volterra integral ({_short(first.text)}, line {first.line}) together with "
                f"{what} is not supported",
                "volterra",
            )
    placeholders = {k.name for k in spec.kernels}
    # Where an integral may stand: a state's equation, a fixed quantity.
    for name, (_, tree, line) in spec.functions.items():
        if names_in(tree) & placeholders:
            raise spec.error(
                line, f"int{{...}} in the user function {name}(...) is not supported", "volterra"
            )
    for name, (tree, line) in spec.aux.items():
        if _closure(spec, tree) & placeholders:
            raise spec.error(
                line,
                f"aux {name} reads a Volterra integral: not supported (write the integral's "
                "own equation, volt w = int{...}, and plot w)",
                "volterra",
            )
    for name, (tree, line) in spec.derived.items():
        if names_in(tree) & placeholders:
            raise spec.error(line, f"int{{...}} in !{name} is not supported", "volterra")
    holders = {n for n, (tree, _) in spec.fixed.items() if _closure(spec, tree) & placeholders}
    states = {n for n, _, _ in spec.states}
    param_like = set(spec.params) | set(spec.numbers) | set(spec.derived) | {"pi", "t"}
    for k in spec.kernels:
        reach = _closure(spec, k.body)
        bad = sorted(reach & holders) or sorted(reach & placeholders)
        if bad:
            raise spec.error(
                k.line,
                f"the integrand of {_short(k.text)} reads {bad[0]!r}, which holds an integral "
                "(the history of integrals is not kept): not supported",
                "volterra",
            )
        if k.factor is not None:
            reach = _closure(spec, k.factor)
            bad = sorted((reach - param_like) & (states | set(spec.fixed) | {T_PRIME}))
            if bad:
                raise spec.error(
                    k.line,
                    f"the kernel K of {_short(k.text)} reads {bad[0]!r}: K is a function of the "
                    "lag t and the parameters (XPPAUT tabulates it once); write int{expr} for a "
                    "kernel of the state",
                    "volterra",
                )


def _delay_line(spec):
    trees = [(tr, line) for _, tr, line in spec.states]
    trees += [(tr, line) for tr, line in spec.fixed.values()]
    trees += [(k.body, k.line) for k in spec.kernels]
    for tree, line in trees:
        for node in walk(tree):
            if isinstance(node, Call) and node.name == "delay":
                return line
    return None


def kernel_label(k: Kernel) -> str:
    """A short text of a kernel for the model's ``kernel_names``."""
    q = f"[{k.mu:g}]" if k.mu else ""
    if k.factor is None:
        return f"int{q}{{{to_text(k.body, 50)}}}".replace(T_PRIME, "t'")
    return f"int{q}{{{to_text(k.factor, 30)}#{to_text(k.body, 30)}}}".replace(T_PRIME, "t'")
