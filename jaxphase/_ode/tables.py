"""XPPAUT tables: ``table name % n xlo xhi formula`` and ``table name file``, as interpolated
arrays.

Semantics are XPPAUT 8's (tabular.c): a table holds ``n`` values at ``x_i = dx i + xlo``,
``dx = (xhi - xlo)/(n - 1)``; a formula table evaluates its formula with ``t`` set to each
``x_i`` (again whenever a parameter changes, as XPPAUT's auto-evaluated tables: here the
values are computed from the traced parameters at every call). ``name(x)`` is linear
interpolation on the segment ``i = (int)((x - xlo)/dx)`` (C truncation), with linear
extrapolation from the first or last segment outside ``[xlo, xhi]``. A file table is XPPAUT's
text format: a line with ``n`` (prefixed ``i`` for XPPAUT's step lookup, ``s`` for its cubic
one), a line with ``xlo``, a line with ``xhi``, then ``n`` lines of values.

The file of a file table is read relative to the .ode file, as text of numbers only, at most
`MAX_TABLE_BYTES` bytes and `MAX_TABLE_POINTS` values; any other content is an error naming
the table file and its line (its contents are never echoed). Two-variable tables
(``table name @ file``) and ``xyvals`` files are refused.
"""

from __future__ import annotations

import dataclasses
import os
import re

import jax.numpy as jnp
import numpy as np

from .errors import ODEFileError

MAX_TABLE_POINTS = 100_000
MAX_TABLE_BYTES = 4_000_000

_ID = r"[A-Za-z_][A-Za-z0-9_]*"
_NUM = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_RE_FORM = re.compile(rf"^({_ID})\s+%\s*(\S+)\s+(\S+)\s+(\S+)\s+(.+)$")
_RE_FILE = re.compile(rf"^({_ID})\s+(\S.*)$")
_RE_NUMLINE = re.compile(rf"\s*({_NUM})\s*")


@dataclasses.dataclass
class Table:
    name: str
    n: int
    xlo: float
    xhi: float
    line: int
    formula: object = None  # expression tree (a formula table), in t
    values: object = None  # numpy array (a file table)
    interp: int = 0  # 0 linear, 1 step ("i" files), 2 cubic ("s" files)


def parse_table(spec, line, rest, where, number) -> Table:
    """``name % n xlo xhi formula`` or ``name file``. ``number`` reads a declaration's value
    (the parser's, passed in: the parser imports this module, not the reverse)."""
    from .expr import parse_expression

    text = rest.strip()
    m = _RE_FORM.match(text)
    if m:
        name = m.group(1).lower()
        if not re.fullmatch(r"\d+", m.group(2)):
            raise where(f"table {name}: the number of points must be an integer", "table")
        n = int(m.group(2))
        xlo, xhi = number("xlo", m.group(3), where), number("xhi", m.group(4), where)
        _check_grid(name, n, xlo, xhi, where)
        return Table(name, n, xlo, xhi, line, formula=parse_expression(m.group(5), where))
    if text.split(None, 1)[1:2] and text.split(None, 1)[1].startswith("@"):
        raise where("two-variable tables (table name @ file) are not supported", "table")
    m = _RE_FILE.match(text)
    if not m:
        raise where("syntax error: expected 'table name % n xlo xhi formula' or 'table name file'")
    name, fname = m.group(1).lower(), m.group(2).strip().strip('"')
    base = os.path.dirname(os.path.abspath(spec.file)) if spec.file != "<string>" else os.getcwd()
    path = os.path.join(base, fname)
    values, interp, xlo, xhi = read_table_file(path, where)
    return Table(name, len(values), xlo, xhi, line, values=values, interp=interp)


def _check_grid(name, n, xlo, xhi, where):
    if not 2 <= n <= MAX_TABLE_POINTS:
        raise where(f"table {name}: {n} points (from 2 to {MAX_TABLE_POINTS})", "table")
    if not xlo < xhi:
        raise where(f"table {name}: xlo must be below xhi, got {xlo} and {xhi}", "table")


def read_table_file(path, where):
    """(values, interp, xlo, xhi) from an XPPAUT table file; errors name the file and line."""
    if not os.path.isfile(path):
        raise where(f"table file {path!r} not found (read relative to the .ode file)", "table")
    size = os.path.getsize(path)
    if size > MAX_TABLE_BYTES:
        raise ODEFileError(path, None, f"table file of {size} bytes (limit {MAX_TABLE_BYTES})")
    with open(path, encoding="utf-8", errors="replace") as f:
        lines = f.read().splitlines()

    def bad(k, what):
        return ODEFileError(path, k, what, "table")

    if not lines:
        raise bad(None, "empty table file")
    head = lines[0].strip()
    interp = 0
    if head[:1] in ("i", "s"):
        interp = 1 if head[0] == "i" else 2
        head = head[1:]
    if not re.fullmatch(r"\s*\d+\s*", head):
        raise bad(
            1, "the first line must be the number of points (xyvals tables are not supported)"
        )
    n = int(head)
    if not 2 <= n <= MAX_TABLE_POINTS:
        raise bad(1, f"{n} points (from 2 to {MAX_TABLE_POINTS})")
    if len(lines) < n + 3:
        raise bad(len(lines), f"the file ends after {max(len(lines) - 3, 0)} of its {n} values")
    nums = []
    for k in range(1, n + 3):
        m = _RE_NUMLINE.fullmatch(lines[k])
        if m is None:
            raise bad(k + 1, "not a number")
        v = float(m.group(1))
        if not np.isfinite(v):
            raise bad(k + 1, "not a finite number")
        nums.append(v)
    if any(ln.strip() for ln in lines[n + 3 :]):
        raise bad(n + 4, f"more lines than the {n} values the first line announces")
    xlo, xhi = nums[0], nums[1]
    if not xlo < xhi:
        raise bad(3, f"xlo must be below xhi, got {xlo} and {xhi}")
    return np.asarray(nums[2:]), interp, xlo, xhi


def grid(table) -> np.ndarray:
    dx = (table.xhi - table.xlo) / float(table.n - 1)
    return dx * np.arange(table.n) + table.xlo


def lookup(table, y, x):
    """XPPAUT's ``lookup(x)`` on values ``y`` (shape ``(n,)``), elementwise in ``x``."""
    n, xlo, xhi = table.n, table.xlo, table.xhi
    dx = (xhi - xlo) / float(n - 1)
    x = jnp.asarray(x, dtype=float)
    i1 = jnp.trunc((x - xlo) / dx)
    ic = jnp.clip(jnp.nan_to_num(i1), 0, n - 2).astype(int)
    y1, y2 = y[ic], y[ic + 1]
    x1 = dx * ic + xlo
    if table.interp == 1:
        inside = y1
    else:
        inside = y1 + (y2 - y1) * (x - x1) / dx
    if table.interp == 2 and n >= 4:
        ik = jnp.clip(ic, 1, n - 3)
        ym, y0, yp, yq = y[ik - 1], y[ik], y[ik + 1], y[ik + 2]
        d = y0
        b = 0.5 * (yp + ym - 2 * y0)
        a = (3 * (y0 - yp) + yq - ym) / 6
        c = (6 * yp - yq - 3 * y0 - 2 * ym) / 6
        tt = (x - xlo) / dx - ik
        cubic = d + tt * (c + tt * (b + tt * a))
        inside = jnp.where((i1 > 0) & (i1 < n - 2), cubic, inside)
    left = y[0] + (y[1] - y[0]) * (x - xlo) / dx
    right = y[n - 1] + (y[n - 1] - y[n - 2]) * (x - xhi) / dx
    return jnp.where((i1 > -1) & (i1 + 1 < n), inside, jnp.where(i1 < 0, left, right))
