"""The names an `.ode` file can use without declaring them (XPPAUT's built-in functions and
reserved words), and the declaration of new ones.

A leaf module: the parser, the translator and the constructs' own modules (special.py, dae.py)
all read it, so that none of them imports another for these (tests/test_imports.py: no circle).
"""

from __future__ import annotations

import jax.numpy as jnp
import jax.scipy.special as jss

from .expr import tokenize


def _mod(a, b):
    # XPPAUT's mod: C's fmod, shifted by b when negative (measured: mod(-1,3) = 2,
    # mod(1,-3) = 1, mod(-1,-3) = -4). Not Python's %, which differs when b < 0.
    r = jnp.fmod(a, b)
    return jnp.where(r < 0, r + b, r)


def _truth(x):
    return jnp.asarray(x) != 0


def _f(cond):
    return jnp.where(cond, 1.0, 0.0)


#: XPPAUT built-in functions: name -> (number of arguments, JAX function).
BUILTINS = {
    "exp": (1, jnp.exp),
    "ln": (1, jnp.log),
    "log": (1, jnp.log),  # natural log in XPPAUT
    "log10": (1, jnp.log10),
    "sqrt": (1, jnp.sqrt),
    "sin": (1, jnp.sin),
    "cos": (1, jnp.cos),
    "tan": (1, jnp.tan),
    "asin": (1, jnp.arcsin),
    "acos": (1, jnp.arccos),
    "atan": (1, jnp.arctan),
    "sinh": (1, jnp.sinh),
    "cosh": (1, jnp.cosh),
    "tanh": (1, jnp.tanh),
    "abs": (1, jnp.abs),
    "sign": (1, jnp.sign),  # sign(0) = 0, as XPPAUT
    "heav": (1, lambda x: _f(jnp.asarray(x) >= 0)),  # heav(0) = 1, as XPPAUT
    "flr": (1, jnp.floor),
    "not": (1, lambda x: _f(jnp.asarray(x) == 0)),
    "erf": (1, jss.erf),
    "erfc": (1, jss.erfc),
    "mod": (2, _mod),
    "min": (2, jnp.minimum),
    "max": (2, jnp.maximum),
    "atan2": (2, jnp.arctan2),  # atan2(y, x)
}

#: Names with a fixed meaning in every expression.
RESERVED = {"t", "pi", "if", "then", "else"}


def _declare(spec, line, name, kind):
    """Every name is declared once (case-insensitively), and not as a built-in."""
    if name in spec.lines:
        raise spec.error(line, f"{name!r} is already defined (line {spec.lines[name]})")
    if name in BUILTINS or name in RESERVED:
        raise spec.error(line, f"{name!r} is a built-in name and cannot be a {kind}")
    spec.lines[name] = line


def _short(s: str, n: int = 40) -> str:
    return s if len(s) <= n else s[: n - 3] + "..."


def assignments(text, where) -> list[tuple[str, str]]:
    """``a=1, b=2`` or ``a=1 b=2``: (name, value text) pairs; a name without ``=value`` gets
    ``"0"``, as in XPPAUT. A value is the run of characters after ``=`` up to a comma or a
    blank (XPPAUT's values have no blanks)."""
    toks = tokenize(text, where)
    out = []
    i = 0
    while toks[i].kind != "end":
        tok = toks[i]
        i += 1
        if tok.kind == "op" and tok.text == ",":
            continue
        if tok.kind != "name":
            raise where(f"syntax error: expected a name, got {_short(tok.text)!r}")
        if not (toks[i].kind == "op" and toks[i].text == "="):
            out.append((tok.text, "0"))
            continue
        i += 1
        if toks[i].kind == "end" or toks[i].text == ",":
            raise where(f"syntax error: no value after {tok.text!r}=")
        j = i + 1
        # the value: tokens that touch each other (no blank between), up to a comma
        while (
            toks[j].kind != "end"
            and toks[j].text != ","
            and toks[j].col == toks[j - 1].col + len(toks[j - 1].text)
        ):
            j += 1
        out.append((tok.text, text[toks[i].col : toks[j - 1].col + len(toks[j - 1].text)]))
        i = j
    return out
