"""XPPAUT's ``special`` network operators, as array operations.

``special name = op(...)`` declares a vector ``name`` that XPPAUT computes from the current
state once per right-hand-side evaluation, after every fixed quantity and before the
equations (main_rhs: fixed quantities, then ``eval_all_nets``, then the equations); an
expression reads its element ``name(x)``: the element ``(int) x`` (C truncation), 0 outside
``0 .. len-1``. The semantics are XPPAUT 8's (simplenet.c), checked against its engine through
xpplab (tests/test_ode_special.py):

- ``conv(type, n, ncon, w, root)``: ``z[i] = sum_{j=-ncon..ncon} w[j+ncon] y[k]``, ``y[k]`` the
  variable ``k`` places after ``root`` in XPPAUT's variable table (the states, then the fixed
  quantities, in file order), ``i = 0..n-1``. ``type`` (its first letter, any case): ``even``
  reflects at the ends, ``k = |i+j|``, and ``k = |2n-2-k|`` for ``n <= k < 2n`` (a term with
  ``|i+j| >= 2n`` is dropped); ``zero`` (or ``0``) drops the terms with ``k`` outside
  ``0..n-1``; ``periodic`` takes ``k = (2n+i+j) mod n``.
- ``fconv(type, n, ncon, w, root1, root2, f)``: as ``conv`` with ``y[k]`` replaced by
  ``f(root2[k], root1[i])`` (the neighbour from ``root2`` is f's *first* argument: XPPAUT's
  comment says the reverse, its code and engine do this).
- ``sparse(n, ncon, w, index, root)``: ``z[i] = sum_{j<ncon} w[i ncon + j] y[c]``,
  ``c = (int) index[i ncon + j]``, the term dropped where ``c < 0``.
- ``fsparse(n, ncon, w, index, root1, root2, f)``: ``y[c]`` replaced by
  ``f(root2[c], root1[i])``.
- ``mmult(n, m, w, root)``: ``z[j] = sum_{i<n} w[j n + i] y[i]``, ``j = 0..m-1`` (m outputs).
- ``fmmult(n, m, w, root1, root2, f)``: ``z[j] = sum_{i<n} w[j n + i] f(root2[i], root1[j])``.
- ``findext(type, n, skip, root)``: over ``y[0], y[skip], ...`` (below ``n``): ``z(0)``
  the maximum, ``z(1)`` its first index, ``z(2)`` the minimum, ``z(3)`` its first index;
  ``type`` 1 computes only the maximum, -1 only the minimum (the other pair stays
  ``y[0]``, 0), 0 both.

``w`` and ``index`` are tables (their values at the table's nodes, ``my_table.y``), here
recomputed from the parameters at every call as the tables are. Each operator is one gather
and one contraction over static index arrays (never unrolled per element).

Refused, with the file and line (XPPAUT would read memory past a table or the variable list,
or the value would depend on more than the current state): sizes that are not positive
integer literals (XPPAUT reads them with ``atoi``), a conv of more than `MAX_TERMS` terms,
tables shorter than the operator reads,
a root window running past XPPAUT's variable table, an ``index`` table that depends on
parameters (its entries pick variables), a fixed quantity, derived parameter or table that
reads a special (XPPAUT evaluates specials after them, so it would see the previous call's
value), ``findext`` elements other than 0..3, and the operators that are not ODEs or not
implemented: ``delmmult``/``delspar`` (delays), ``gill`` (Gillespie's stochastic simulation),
``fftcon``, ``interp``, ``import`` (C code).
"""

from __future__ import annotations

import dataclasses
import re
import types

import jax.numpy as jnp
import numpy as np

from .expr import Call, Shift, Sum, calls_in, walk

#: The most terms one operator may sum (its gather is that large; the corpus's largest has
#: 2 10^4). sparse and mmult are bounded by their tables (tables.MAX_TABLE_POINTS).
MAX_TERMS = 2_000_000

_ID = r"[A-Za-z_][A-Za-z0-9_]*"
_RE_SPECIAL = re.compile(rf"^({_ID})\s*=\s*({_ID})\s*\((.*)\)\s*$")
_RE_INT = re.compile(r"[-+]?\d+")

#: XPPAUT's operators by the prefix it reads (simplenet.c is_network: the upper-cased,
#: de-spaced right-hand side starts with it), longest first where prefixes overlap.
_PREFIXES = (
    ("FCONV", "fconv"),
    ("FSPAR", "fsparse"),
    ("FFTC", "fftcon"),
    ("FMMUL", "fmmult"),
    ("FINDE", "findext"),
    ("CONV", "conv"),
    ("SPAR", "sparse"),
    ("MMUL", "mmult"),
    ("GILL", "gill"),
    ("INTER", "interp"),
    ("DELM", "delmmult"),
    ("DELS", "delspar"),
    ("IMPO", "import"),
)

#: op -> argument names (XPPAUT's order).
_ARGS = {
    "conv": ("type", "n", "ncon", "w", "root"),
    "fconv": ("type", "n", "ncon", "w", "root1", "root2", "f"),
    "sparse": ("n", "ncon", "w", "index", "root"),
    "fsparse": ("n", "ncon", "w", "index", "root1", "root2", "f"),
    "mmult": ("n", "m", "w", "root"),
    "fmmult": ("n", "m", "w", "root1", "root2", "f"),
    "findext": ("type", "n", "skip", "root"),
}

_REFUSED = {
    "delmmult": (
        "special delmmult (network coupling through delays) is not supported (plain "
        "delay(x, tau) is: docs/delays.md)",
        "delay",
    ),
    "delspar": (
        "special delspar (sparse coupling through delays) is not supported (plain "
        "delay(x, tau) is: docs/delays.md)",
        "delay",
    ),
    "gill": (
        "special gill (Gillespie's stochastic simulation algorithm, a random jump process) is "
        "not supported: jaxphase analyses ODEs",
        "special gill",
    ),
    "fftcon": ("special fftcon (FFT convolution) is not supported: use conv", "special fftcon"),
    "interp": ("special interp (interpolated variables) is not supported", "special interp"),
    "import": ("special import (C-coded right-hand sides) is not supported", "special import"),
}


@dataclasses.dataclass
class Special:
    """One ``special`` declaration; ``check_specials`` fills in the index arrays."""

    name: str
    op: str
    args: dict
    line: int
    n_out: int = 0
    plan: object = None  # op-specific static arrays


def parse_special(spec, line, rest, where) -> None:
    """Read ``name = op(arg, ...)`` (one line of ``special``) into ``spec.specials``."""
    from .names import _declare

    text = re.sub(r"\s+", " ", rest.strip())
    m = _RE_SPECIAL.match(text)
    if not m:
        raise where("syntax error: expected 'special name = operator(arguments)'", "special")
    name, opword, inner = m.group(1).lower(), m.group(2), m.group(3)
    up = opword.upper()
    op = next((o for p, o in _PREFIXES if up.startswith(p)), None)
    if op is None:
        raise where(
            f"unknown special operator {opword[:20]!r} (XPPAUT's: conv, fconv, sparse, "
            "fsparse, mmult, fmmult, findext, ...)",
            "special",
        )
    if op in _REFUSED:
        msg, construct = _REFUSED[op]
        raise where(msg, construct)
    raw = [a.strip() for a in inner.split(",")]
    want = _ARGS[op]
    if len(raw) != len(want):
        raise where(
            f"special {op} takes {len(want)} arguments ({', '.join(want)}), got {len(raw)}",
            "special",
        )
    args = {}
    for key, a in zip(want, raw):
        if key in ("n", "ncon", "m", "skip"):
            if not _RE_INT.fullmatch(a) or int(a) <= 0:
                raise where(
                    f"special {name}: {key} must be a positive integer literal, got "
                    f"{a[:20]!r} (XPPAUT reads it with atoi)",
                    "special",
                )
            args[key] = int(a)
        elif key == "type" and op == "findext":
            if not _RE_INT.fullmatch(a) or int(a) not in (-1, 0, 1):
                raise where(f"special {name}: findext's type must be -1, 0 or 1", "special")
            args[key] = int(a)
        elif key == "type":
            first = a[:1].upper()
            kind = {"E": "even", "0": "zero", "Z": "zero", "P": "periodic"}.get(first)
            if kind is None:
                raise where(
                    f"special {name}: {a[:20]!r} is not a convolution type (even, zero or "
                    "periodic)",
                    "special",
                )
            args[key] = kind
        else:
            if not re.fullmatch(_ID, a):
                raise where(f"special {name}: {key} must be a name, got {a[:20]!r}", "special")
            args[key] = a.lower()
    _declare(spec, line, name, "special")
    spec.specials[name] = Special(name, op, args, line)


# -- checks -------------------------------------------------------------------------------------


def _table_len(spec, sp, key, need, what):
    name = sp.args[key]
    tab = spec.tables.get(name)
    if tab is None:
        raise spec.error(sp.line, f"special {sp.name}: {name!r} is not a table", "special")
    if tab.n < need:
        raise spec.error(
            sp.line,
            f"special {sp.name}: table {name} has {tab.n} values, {what} reads {need}",
            "special",
        )
    return tab


def _window(spec, sp, key, length):
    """The names ``root, root+1, ..., root+length-1`` in XPPAUT's variable table."""
    root = sp.args[key]
    pos = spec.table_pos.get(root)
    if pos is None:
        raise spec.error(
            sp.line,
            f"special {sp.name}: {root!r} is not a state variable or fixed quantity",
            "special",
        )
    if pos + length > len(spec.table):
        raise spec.error(
            sp.line,
            f"special {sp.name}: reads {length} variables from {root} (position {pos}), past "
            f"the end of XPPAUT's variable table (the states, then the fixed quantities: "
            f"{len(spec.table)})",
            "special",
        )
    return np.array(spec.table[pos : pos + length], dtype=object)


def _static_table(spec, sp, key, static):
    from .tables import grid

    static_value, _NotStatic = static

    tab = spec.tables[sp.args[key]]
    if tab.formula is None:
        return np.asarray(tab.values, dtype=float)
    known = types.SimpleNamespace(numbers={**spec.numbers, "t": grid(tab)})
    try:
        v = static_value(tab.formula, known)
    except _NotStatic:
        raise spec.error(
            sp.line,
            f"special {sp.name}: the index table {tab.name} must not depend on parameters "
            "(its entries pick the variables)",
            "special",
        ) from None
    return np.broadcast_to(np.asarray(v, dtype=float), (tab.n,))


def _check_function(spec, sp):
    from .names import BUILTINS

    f = sp.args["f"]
    if f in BUILTINS:
        if BUILTINS[f][0] != 2:
            raise spec.error(sp.line, f"special {sp.name}: {f} takes one argument, not two")
        return
    if f not in spec.functions or len(spec.functions[f][0]) != 2:
        raise spec.error(
            sp.line, f"special {sp.name}: {f!r} is not a function of two arguments", "special"
        )
    for g in _reached_functions(spec, spec.functions[f][1]) | {f}:
        tree = spec.functions[g][1]
        if any(isinstance(n, (Sum, Shift)) for n in walk(tree)):
            raise spec.error(
                sp.line,
                f"special {sp.name}: function {g} uses sum or shift, which special {sp.op} "
                "does not support",
                "special",
            )


def _reached_functions(spec, tree) -> set:
    out, todo = set(), list(calls_in(tree))
    while todo:
        g = todo.pop()
        if g in out or g not in spec.functions:
            continue
        out.add(g)
        todo.extend(calls_in(spec.functions[g][1]))
    return out


def _reads_special(spec, tree):
    """The first special that ``tree`` calls, directly or through user functions."""
    names = calls_in(tree)
    for g in _reached_functions(spec, tree):
        names |= calls_in(spec.functions[g][1])
    hit = sorted(names & set(spec.specials))
    return hit[0] if hit else None


def _conv_plan(kind, n, ncon):
    i = np.arange(n)[:, None]
    j = np.arange(-ncon, ncon + 1)[None, :]
    if kind == "even":
        k = np.abs(i + j)
        keep = k < 2 * n
        k = np.where(k >= n, np.abs(2 * n - 2 - k), k)
    elif kind == "zero":
        k = i + j
        keep = (k >= 0) & (k < n)
    else:
        k = np.fmod(2 * n + i + j, n)  # C's %, as XPPAUT
        keep = np.ones(k.shape, dtype=bool)
    keep = np.broadcast_to(keep, k.shape)
    return k, keep


def check_specials(spec, static) -> None:
    """Validate every special against the tables and XPPAUT's variable table, and build its
    static index arrays; refuse definitions that read a special (see the module docstring)."""
    for sp in spec.specials.values():
        a, op = sp.args, sp.op
        if op in ("conv", "fconv"):
            n, ncon = a["n"], a["ncon"]
            _table_len(spec, sp, "w", 2 * ncon + 1, f"conv with ncon={ncon}")
            if n * (2 * ncon + 1) > MAX_TERMS:
                raise spec.error(
                    sp.line,
                    f"special {sp.name}: {n} x {2 * ncon + 1} terms (limit {MAX_TERMS})",
                    "special",
                )
            k, keep = _conv_plan(a["type"], n, ncon)
            kk = k[keep]
            if kk.size and (kk.min() < 0 or kk.max() >= n):
                raise spec.error(
                    sp.line,
                    f"special {sp.name}: {a['type']} convolution of {n} with ncon={ncon} reads "
                    f"outside the {n} variables (XPPAUT would read other memory)",
                    "special",
                )
            roots = ("root",) if op == "conv" else ("root1", "root2")
            sp.plan = {
                "k": np.where(keep, k, 0),
                "keep": keep,
                "windows": [_window(spec, sp, r, n) for r in roots],
            }
            sp.n_out = n
        elif op in ("sparse", "fsparse"):
            n, ncon = a["n"], a["ncon"]
            _table_len(spec, sp, "w", n * ncon, f"sparse of {n} x {ncon}")
            _table_len(spec, sp, "index", n * ncon, f"sparse of {n} x {ncon}")
            c = _static_table(spec, sp, "index", static)[: n * ncon]
            if not np.all(np.isfinite(c)):
                raise spec.error(
                    sp.line, f"special {sp.name}: the index table has values that are not finite"
                )
            c = np.trunc(c).astype(np.int64).reshape(n, ncon)
            keep = c >= 0
            reach = int(c.max()) + 1 if keep.any() else 1
            src = "root" if op == "sparse" else "root2"
            windows = {src: _window(spec, sp, src, reach)}
            if op == "fsparse":
                windows["root1"] = _window(spec, sp, "root1", n)
            sp.plan = {"k": np.where(keep, c, 0), "keep": keep, "windows": windows}
            sp.n_out = n
        elif op in ("mmult", "fmmult"):
            n, m = a["n"], a["m"]
            _table_len(spec, sp, "w", n * m, f"mmult of {n} x {m}")
            if op == "mmult":
                windows = {"root": _window(spec, sp, "root", n)}
            else:
                windows = {
                    "root1": _window(spec, sp, "root1", m),
                    "root2": _window(spec, sp, "root2", n),
                }
            sp.plan = {"windows": windows}
            sp.n_out = m
        else:  # findext
            n, skip = a["n"], a["skip"]
            sp.plan = {
                "windows": {"root": _window(spec, sp, "root", n)},
                "sel": np.arange(0, n, skip),
            }
            sp.n_out = 4
        if "f" in a:
            _check_function(spec, sp)
    if not spec.specials:
        return
    defs = [(name, tree, line, "fixed quantity") for name, (tree, line) in spec.fixed.items()]
    defs += [(name, tree, line, "derived parameter") for name, (tree, line) in spec.derived.items()]
    defs += [
        (name, tab.formula, tab.line, "table")
        for name, tab in spec.tables.items()
        if tab.formula is not None
    ]
    for name, tree, line, what in defs:
        hit = _reads_special(spec, tree)
        if hit is not None:
            raise spec.error(
                line,
                f"{what} {name} reads special {hit}: XPPAUT computes specials after every "
                "fixed quantity, so it would see the value of the previous evaluation (use it "
                "in an equation or aux instead)",
                "special",
            )
    for sp in spec.specials.values():
        if "f" in sp.args and sp.args["f"] in spec.functions:
            hit = _reads_special(spec, spec.functions[sp.args["f"]][1])
            if hit is not None:
                raise spec.error(
                    sp.line, f"special {sp.name}: its function reads special {hit}", "special"
                )
    _check_findext_calls(spec, static)


def _check_findext_calls(spec, static):
    static_value, _NotStatic = static

    finds = {n for n, sp in spec.specials.items() if sp.op == "findext"}
    if not finds:
        return
    trees = [(tree, line) for _, tree, line in spec.states]
    trees += list(spec.aux.values()) + [(tr, ln) for _, tr, ln in spec.functions.values()]
    for tree, line in trees:
        for node in walk(tree):
            if isinstance(node, Call) and node.name in finds and len(node.args) == 1:
                try:
                    k = float(static_value(node.args[0], spec))
                except (_NotStatic, TypeError):
                    k = None
                if k is None or not 0 <= int(k) <= 3:
                    raise spec.error(
                        line,
                        f"{node.name}(...) of a findext special must be a number 0..3 (max, "
                        "its index, min, its index)",
                        "special",
                    )


def time_use(spec, sp, uses) -> bool:
    """Whether a special reads ``t`` (through the fixed quantities of its windows or its
    function)."""
    names = set()
    for w in _windows(sp):
        names.update(str(x) for x in w)
    if any(uses.get(n) for n in names):
        return True
    return bool(sp.args.get("f") and uses.get(sp.args["f"]))


def _windows(sp):
    w = sp.plan["windows"]
    return list(w.values()) if isinstance(w, dict) else list(w)


# -- evaluation ---------------------------------------------------------------------------------


def _apply_function(scope, fname, a, b):
    from .names import BUILTINS

    if fname in BUILTINS:
        return BUILTINS[fname][1](a, b)
    fargs, tree, _ = scope.spec.functions[fname]
    return jnp.asarray(scope.evaluate(tree, env=dict(zip(fargs, (a, b)))), dtype=float)


def special_values(scope, name):
    """The vector of a special (shape ``(len,)`` + the scope's batch axes), computed once per
    evaluation."""
    key = ("special", name)
    if key in scope.blocks:
        return scope.blocks[key]
    sp = scope.spec.specials[name]
    a, op, plan = sp.args, sp.op, sp.plan

    def gather(win):
        return jnp.asarray(scope.gather(win), dtype=float)

    def expand(mask, v):
        return mask.reshape(mask.shape + (1,) * (jnp.ndim(v) - mask.ndim))

    if op in ("conv", "fconv", "sparse", "fsparse"):
        k, keep = plan["k"], plan["keep"]
        if op in ("conv", "fconv"):
            wmat = scope.table_values(a["w"])[: 2 * a["ncon"] + 1]
        else:
            wmat = scope.table_values(a["w"])[: k.size].reshape(k.shape)
        if op == "conv":
            terms = gather(plan["windows"][0])[k]
        elif op == "sparse":
            terms = gather(plan["windows"]["root"])[k]
        else:
            if op == "fconv":
                x1, x2 = (gather(w) for w in plan["windows"])
            else:
                x1, x2 = gather(plan["windows"]["root1"]), gather(plan["windows"]["root2"])
            terms = _apply_function(scope, a["f"], x2[k], x1[:, None])
            terms = jnp.broadcast_to(terms, k.shape + x2.shape[1:])
        terms = jnp.where(expand(keep, terms), terms, 0.0)
        if wmat.ndim == 1:  # conv, fconv: the same weights on every row, a matrix product
            out = jnp.einsum("ij...,j->i...", terms, wmat)
        else:
            out = jnp.einsum("ij,ij...->i...", wmat, terms)
    elif op == "mmult":
        n, m = a["n"], a["m"]
        wmat = scope.table_values(a["w"])[: n * m].reshape(m, n)
        out = jnp.einsum("ji,i...->j...", wmat, gather(plan["windows"]["root"]))
    elif op == "fmmult":
        n, m = a["n"], a["m"]
        wmat = scope.table_values(a["w"])[: n * m].reshape(m, n)
        x1, x2 = gather(plan["windows"]["root1"]), gather(plan["windows"]["root2"])
        terms = _apply_function(scope, a["f"], x2[None, :], x1[:, None])
        terms = jnp.broadcast_to(terms, (m, n) + jnp.shape(terms)[2:])
        out = jnp.einsum("ji,ji...->j...", wmat, terms)
    else:  # findext
        y = gather(plan["windows"]["root"])
        sel = plan["sel"]
        ys = y[sel]
        zero = jnp.zeros_like(y[0])
        ymax, imax, ymin, imin = y[0], zero, y[0], zero
        if a["type"] in (0, 1):
            i = jnp.argmax(ys, axis=0)  # the first maximum, as XPPAUT's strict '>'
            ymax, imax = jnp.max(ys, axis=0), jnp.asarray(sel, dtype=float)[i]
        if a["type"] in (0, -1):
            i = jnp.argmin(ys, axis=0)
            ymin, imin = jnp.min(ys, axis=0), jnp.asarray(sel, dtype=float)[i]
        out = jnp.stack([ymax, imax, ymin, imin])
    scope.blocks[key] = out
    return out


def special_call(scope, name, x):
    """``name(x)``: element ``(int) x`` (C truncation) of the special, 0 outside its range."""
    v = special_values(scope, name)
    n = v.shape[0]
    x = jnp.asarray(x, dtype=float)
    idx = jnp.trunc(jnp.nan_to_num(x, nan=-1.0, posinf=-1.0, neginf=-1.0))
    ok = (idx >= 0) & (idx < n)
    ic = jnp.clip(idx, 0, n - 1).astype(int)
    if v.ndim == 1:
        got = v[ic]
    else:  # batch axes (aux outputs): one element per batch entry
        bshape = jnp.broadcast_shapes(ic.shape, v.shape[1:])
        got = jnp.take_along_axis(
            jnp.broadcast_to(v, (n,) + bshape), jnp.broadcast_to(ic, bshape)[None], axis=0
        )[0]
    return jnp.where(ok, got, 0.0)
