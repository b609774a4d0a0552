"""XPPAUT arrays: ``x[1..n]' = ...`` lines, ``[j]`` index arithmetic, ``sum(i1,i2)of(...)``.

XPPAUT expands arrays as text before it parses anything (form_ode.c: ``search_array`` finds the
range ``[a..b]`` of a line, the last one if there are several, and replaces it by ``[j]``;
``subsk`` then writes the line out once per ``j`` from ``a`` to ``b``, in that order, with every
``[j+n]`` / ``[j-n]`` / ``[j*n]`` replaced by the number and every ``[n]`` by ``n``). So
``v[j+1]`` at ``j = 200`` is the name ``v201``, which must exist (a fixed quantity
``v201 = v200`` is XPPAUT's idiom for a boundary), ``[j]`` alone is the number ``j``, and every
statement kind can be an array line (``par``, ``init``, ``aux``, ``x[a..b](0)=``, ...).

jaxphase does the same expansion, so that the names, the order of the states and every check
are XPPAUT's, and keeps, for an equation ``x[a..b]' = ...`` or a fixed quantity
``s[a..b] = ...``, its template: the vector field evaluates the template once over all ``j``
(a gather of the indexed names) instead of once per element, so that a 200-cell chain traces
as one expression, not 200. A fixed array whose elements depend on each other
(``an[2..20] = ... + an[j-1]``, a recurrence) is evaluated element by element.

Refused, with the file and line: ranges that are not integer literals (XPPAUT reads ``[1..n]``
as ``[1..0]``), two ranges on one line, indices other than ``j``, ``j+n``, ``j-n``, ``j*n`` or a
number, a negative index glued to a name (``x[j-1]`` at ``j = 0`` is ``x-1``, x minus 1, in
XPPAUT), and arrays of more than `MAX_ELEMENTS` elements.
"""

from __future__ import annotations

import dataclasses
import re

from .expr import parse_index

#: The most elements one array line may expand to, and in all (XPPAUT's own limit on
#: variables is a few thousand; the largest corpus file has 201 cells).
MAX_ELEMENTS = 5000
MAX_TOTAL_ELEMENTS = 20000

_RE_RANGE = re.compile(r"\[([^\[\]]*)\.\.([^\[\]]*)\]")
_RE_INT = re.compile(r"\s*([-+]?\d+)\s*")
_ID = r"[A-Za-z_][A-Za-z0-9_]*"
_RE_ODE = re.compile(rf"^({_ID})\s*\[j\]\s*'\s*=(?!=)(.*)$")
_RE_DDT = re.compile(rf"^d({_ID})\s*\[j\]\s*/\s*dt\s*=(?!=)(.*)$", re.IGNORECASE)
_RE_FIXED = re.compile(rf"^({_ID})\s*\[j\]\s*=(?!=)(.*)$")


@dataclasses.dataclass
class ArrayBlock:
    """An array equation or fixed array, kept as a template for vectorized evaluation.

    ``kind``: ``"ode"`` or ``"fixed"``; ``names``: the expanded names, in XPPAUT's order;
    ``ks``: the values of ``j``; ``text``: the template's right-hand side (``[j]`` forms);
    ``tree``: its parse (`Index` and `JNum` nodes), filled in by the parser."""

    kind: str
    base: str
    ks: tuple
    names: tuple
    text: str
    line: int
    tree: object = None
    vectorized: bool = True


def find_range(s: str, where):
    """``(a, b, template)`` for a line with an array range ``[a..b]`` (replaced by ``[j]`` in
    the template), or None."""
    ranges = list(_RE_RANGE.finditer(s))
    if not ranges:
        return None
    if len(ranges) > 1:
        raise where("two array ranges [a..b] on one line (XPPAUT uses the last)", "array")
    m = ranges[0]
    lo, hi = _RE_INT.fullmatch(m.group(1)), _RE_INT.fullmatch(m.group(2))
    if lo is None or hi is None:
        raise where(
            f"array range [{m.group(1)[:20]}..{m.group(2)[:20]}] must be two integers (XPPAUT "
            "reads a name there as 0)",
            "array",
        )
    a, b = int(lo.group(1)), int(hi.group(1))
    if abs(b - a) + 1 > MAX_ELEMENTS:
        raise where(
            f"array range [{a}..{b}] has {abs(b - a) + 1} elements (limit {MAX_ELEMENTS})",
            "array",
        )
    return a, b, s[: m.start()] + "[j]" + s[m.end() :]


def subsk(text: str, k, where) -> str:
    """The line at ``j = k`` (``k`` None outside an array line): every ``[...]`` replaced by
    its number, as XPPAUT's ``subsk`` does (``int[`` of a Volterra kernel is left alone)."""
    if "[" not in text:
        return text
    out: list[str] = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c != "[" or text[max(0, i - 3) : i].lower() == "int":
            out.append(c)
            i += 1
            continue
        end = text.find("]", i)
        if end < 0:
            raise where("array index without ']'", "array")
        spec = parse_index(text[i + 1 : end], where)
        if spec[0] == "j":
            if k is None:
                raise where("[j] outside an array line (x[1..n]...)", "array")
            value = spec[1] * k + spec[2]
        else:
            value = spec[1]
        glued = bool(out) and (out[-1][-1:].isalnum() or out[-1][-1:] == "_")
        if value < 0 and glued:
            raise where(
                f"array index {value} ({text[max(0, i - 8) : end + 1]} at j={k}): XPPAUT would "
                f"read it as a subtraction; define the element or change the range",
                "array",
            )
        out.append(str(value))
        i = end + 1
    return "".join(out)


def expand(s: str, where):
    """``(lines, block)``: the statement as XPPAUT writes it out (one line, or one per j), and
    the `ArrayBlock` of an array equation or fixed array (else None)."""
    r = find_range(s, where)
    if r is None:
        return [subsk(s, None, where)], None
    a, b, template = r
    step = 1 if b >= a else -1
    ks = tuple(range(a, b + step, step))
    lines = [subsk(template, k, where) for k in ks]
    t = template.strip()
    block = None
    for kind, rx in (("ode", _RE_ODE), ("ode", _RE_DDT), ("fixed", _RE_FIXED)):
        m = rx.match(t)
        if m and not t.startswith("!"):
            base = m.group(1).lower()
            names = tuple(f"{base}{k}" for k in ks)
            block = ArrayBlock(kind, base, ks, names, m.group(2), None)
            break
    return lines, block
