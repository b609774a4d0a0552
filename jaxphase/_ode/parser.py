"""Read an XPPAUT .ode file into an `ODESpec`: statements, declarations, sets and options.

The statement forms follow XPPAUT 8's documented ODE-file format (``x' = f``, ``dx/dt = f``,
``par``/``init``/``number``/``aux``/``set``/``@``, ``name = expr`` fixed quantities, ``f(u, v) =
expr`` user functions, ``!name = expr`` derived parameters, ``#`` comments, ``"`` notes,
``done``). Anything whose meaning differs from an autonomous ODE (maps, delays, noise, tables,
Markov chains, events, arrays, DAEs) is refused, naming the file, line and construct: a model
that runs with a silently different meaning is worse than one that does not load.
"""

from __future__ import annotations

import dataclasses
import re

from .errors import ODEFileError
from .expr import ExprParser, Name, Num, Unary, parse_expression, tokenize

#: Keyword -> statement kind. XPPAUT reads the first word; these are the spellings it accepts.
_KEYWORDS = {
    **dict.fromkeys(["p", "par", "param", "params", "parameter", "parameters"], "par"),
    **dict.fromkeys(["i", "init", "initial"], "init"),
    **dict.fromkeys(["n", "num", "number", "numbers"], "number"),
    **dict.fromkeys(["a", "aux"], "aux"),
    **dict.fromkeys(["d", "done"], "done"),
    **dict.fromkeys(["o", "opt", "option", "options"], "option"),
    **dict.fromkeys(["b", "bdry", "bndry"], "bdry"),
    **dict.fromkeys(["only"], "only"),
    **dict.fromkeys(["w", "wie", "wiener"], "wiener"),
    **dict.fromkeys(["t", "tab", "table"], "table"),
    **dict.fromkeys(["m", "markov"], "markov"),
    **dict.fromkeys(["g", "global"], "global"),
    **dict.fromkeys(["special"], "special"),
    **dict.fromkeys(["solv", "solve"], "dae"),
    **dict.fromkeys(["v", "vol", "volt", "volterra"], "volterra"),
    **dict.fromkeys(["export"], "export"),
    **dict.fromkeys(["set"], "set"),
}

#: Statement kinds refused, with the reason printed.
_REFUSED = {
    "wiener": "wiener (noise) is not supported: use jaxphase's stochastic models (simulate_sde)",
    "table": "table (tabulated functions) is not supported",
    "markov": "markov (Markov-chain variables) is not supported",
    "global": "global (events with resets) is not supported: use the hybrid tools "
    "(find_hybrid_cycle)",
    "special": "special (network operators) is not supported",
    "dae": "solv (algebraic variables, DAEs) is not supported",
    "volterra": "Volterra integral equations are not supported",
    "export": "export (C-coded right-hand sides) is not supported",
}

#: Options read from ``@`` lines; the rest (plot windows, AUTO settings, ...) are noted.
READ_OPTIONS = ("total", "dt", "trans", "meth", "t0")


@dataclasses.dataclass
class ODESpec:
    """A parsed .ode file (names lower-cased, values as floats, expressions as trees)."""

    file: str
    states: list = dataclasses.field(default_factory=list)  # (name, tree, line)
    params: dict = dataclasses.field(default_factory=dict)  # name -> float
    numbers: dict = dataclasses.field(default_factory=dict)  # name -> float
    init: dict = dataclasses.field(default_factory=dict)  # state -> float
    fixed: dict = dataclasses.field(default_factory=dict)  # name -> (tree, line)
    derived: dict = dataclasses.field(default_factory=dict)  # name -> (tree, line)
    functions: dict = dataclasses.field(default_factory=dict)  # name -> (args, tree, line)
    aux: dict = dataclasses.field(default_factory=dict)  # name -> (tree, line)
    options: dict = dataclasses.field(default_factory=dict)  # name -> str
    sets: dict = dataclasses.field(default_factory=dict)  # name -> (text, line)
    notes: list = dataclasses.field(default_factory=list)
    lines: dict = dataclasses.field(default_factory=dict)  # declared name -> line

    def error(self, line, message, construct=None) -> ODEFileError:
        return ODEFileError(self.file, line, message, construct)


_ID = r"[A-Za-z_][A-Za-z0-9_]*"
_RE_DERIVED = re.compile(rf"^!\s*({_ID})\s*=(?!=)(.*)$")
_RE_PRIME = re.compile(rf"^({_ID})\s*'\s*=(?!=)(.*)$")
_RE_DDT = re.compile(rf"^d({_ID})\s*/\s*dt\s*=(?!=)(.*)$", re.IGNORECASE)
_RE_ARRAY = re.compile(rf"^!?\s*{_ID}\s*\[")
_RE_MAP = re.compile(rf"^({_ID})\s*\(\s*t\s*\+\s*1\s*\)\s*=", re.IGNORECASE)
_RE_VOLT = re.compile(rf"^({_ID})\s*\(\s*t\s*\)\s*=", re.IGNORECASE)
_RE_INIT = re.compile(rf"^({_ID})\s*\(\s*0\s*\)\s*=(?!=)(.*)$")
_RE_FUNC = re.compile(rf"^({_ID})\s*\(([^()]*)\)\s*=(?!=)(.*)$")
_RE_FIXED = re.compile(rf"^({_ID})\s*=(?!=)(.*)$")
_RE_DAE = re.compile(r"^0\s*=")


def _logical_lines(text: str):
    """(line number, text) pairs, continuation lines (ending in ``\\``) joined."""
    buf, start = "", None
    for k, raw in enumerate(text.splitlines(), 1):
        s = raw.rstrip()
        if start is None:
            start = k
        if s.endswith("\\"):
            buf += s[:-1] + " "
            continue
        yield start, buf + s
        buf, start = "", None
    if buf:
        yield start, buf


def parse_ode(text: str, file: str = "<string>") -> ODESpec:
    """Parse the text of an .ode file; ``file`` names it in errors."""
    spec = ODESpec(file=file)
    ignored_options: list[str] = []
    ended = False
    for line, raw in _logical_lines(text):
        s = raw.strip()
        if not s:
            continue
        if s.startswith("#"):
            if s.lower().startswith("#include"):
                raise spec.error(line, "#include is not supported: paste the file in", "#include")
            continue
        if s.startswith('"'):
            continue  # XPPAUT's interactive tutorial text
        # An inline '#' starts a comment (no expression contains one).
        s = s.split("#", 1)[0].strip()
        if not s:
            continue
        _statement(spec, line, s, ignored_options)
        if spec.options.pop("__done__", None):
            ended = True
            break
    if not ended:
        spec.notes.append("no 'done' line (read to the end of the file)")
    if ignored_options:
        spec.notes.append("ignored @ options: " + ", ".join(dict.fromkeys(ignored_options)))
    if not spec.states:
        raise spec.error(None, "no differential equations (x' = ... or dx/dt = ...) found")
    return spec


def _declare(spec, line, name, kind):
    """Every name is declared once (case-insensitively), and not as a built-in."""
    from .translate import BUILTINS, RESERVED

    if name in spec.lines:
        raise spec.error(line, f"{name!r} is already defined (line {spec.lines[name]})")
    if name in BUILTINS or name in RESERVED:
        raise spec.error(line, f"{name!r} is a built-in name and cannot be a {kind}")
    spec.lines[name] = line


def _statement(spec: ODESpec, line: int, s: str, ignored_options: list) -> None:
    def where(msg, construct=None):
        return spec.error(line, msg, construct)

    if s.startswith("@"):
        for k, v in _options(s[1:], where):
            if k in READ_OPTIONS:
                spec.options[k] = v
            else:
                ignored_options.append(k)
        return
    if _RE_ARRAY.match(s):
        raise where("arrays (x[1..n]) are not supported: write the equations out", "array")
    if _RE_DAE.match(s):
        raise where("algebraic constraints (0 = ...) are not supported", "dae")
    m = _RE_DERIVED.match(s)
    if m:
        name = m.group(1).lower()
        _declare(spec, line, name, "derived parameter")
        spec.derived[name] = (parse_expression(m.group(2), where), line)
        return
    m = _RE_PRIME.match(s) or _RE_DDT.match(s)
    if m:
        name = m.group(1).lower()
        _declare(spec, line, name, "state variable")
        spec.states.append((name, parse_expression(m.group(2), where), line))
        return
    if _RE_MAP.match(s):
        raise where("maps (x(t+1) = ...) are not supported: jaxphase needs an ODE", "map")
    if _RE_VOLT.match(s) and re.search(r"\bint\s*[{\[]", s, re.IGNORECASE):
        # x(t) = ... int{...}: a Volterra equation. Without int{}, f(t) = ... is a function of t.
        raise where("Volterra equations (x(t) = ... int{...}) are not supported", "volterra")
    m = _RE_INIT.match(s)
    if m:
        spec.init[m.group(1).lower()] = (_value(m.group(2), where, spec), line)
        return
    m = _RE_FUNC.match(s)
    if m:
        name = m.group(1).lower()
        args = tuple(a.strip().lower() for a in m.group(2).split(",")) if m.group(2).strip() else ()
        for a in args:
            if not re.fullmatch(_ID, a):
                raise where(f"bad argument {a!r} in the definition of function {name!r}")
        if len(args) > 9:
            raise where(f"function {name!r} has {len(args)} arguments; XPPAUT allows 9")
        if len(set(args)) != len(args):
            raise where(f"function {name!r} repeats an argument name")
        _declare(spec, line, name, "function")
        spec.functions[name] = (args, parse_expression(m.group(3), where), line)
        return
    m = _RE_FIXED.match(s)
    if m:
        name = m.group(1).lower()
        _declare(spec, line, name, "fixed quantity")
        spec.fixed[name] = (parse_expression(m.group(2), where), line)
        return
    word, _, rest = s.partition(" ")
    word = word.lower()
    # "par(a=1)"-like glued forms are not XPPAUT's; the first word must stand alone.
    kind = _KEYWORDS.get(word)
    if kind is None:
        raise where(f"unknown statement {word!r}")
    if kind in _REFUSED:
        raise where(_REFUSED[kind], word)
    if kind == "done":
        spec.options["__done__"] = "1"
        return
    if kind in ("par", "number"):
        target = spec.params if kind == "par" else spec.numbers
        for k, v in _assignments(rest, where, values="number", spec=spec):
            _declare(spec, line, k, "parameter" if kind == "par" else "number")
            target[k] = v
        return
    if kind == "init":
        for k, v in _assignments(rest, where, values="number", spec=spec):
            spec.init[k] = (v, line)
        return
    if kind == "aux":
        # XPPAUT lets aux names carry dots (aux P.E.=pe): they are output labels only.
        m = re.match(r"^([A-Za-z_][A-Za-z0-9_.]*)\s*=(?!=)(.*)$", rest.strip())
        if not m:
            raise where("syntax error: expected 'aux name = expression'")
        name = m.group(1).lower()
        if name in spec.aux:
            raise where(f"aux {name!r} is already defined")
        spec.aux[name] = (parse_expression(m.group(2), where), line)
        return
    if kind == "set":
        m = re.match(rf"^({_ID})\s*\{{(.*)\}}\s*$", rest.strip())
        if not m:
            raise where("syntax error: expected 'set name {a=1, b=2}'")
        # Kept as text and read only when selected: XPPAUT files often carry sets with typos
        # in plot options that XPPAUT never notices unless the set is used.
        spec.sets[m.group(1).lower()] = (m.group(2), line)
        return
    if kind in ("option", "bdry", "only"):
        spec.notes.append(f"line {line}: ignored '{word}' (it does not change the equations)")
        return
    raise where(f"unknown statement {word!r}")  # pragma: no cover (every kind is handled)


def _options(text, where):
    """``@ total=100, dt=.05 axes=3d``: (name, value text) pairs."""
    out = []
    for item in re.split(r"[,\s]+(?=[A-Za-z_][A-Za-z0-9_]*\s*=)", text.strip()):
        item = item.strip().rstrip(",")
        if not item:
            continue
        m = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)\s*=\s*(\S+?)", item)
        if not m:
            raise where(f"syntax error in @ options: {item!r}")
        out.append((m.group(1).lower(), m.group(2).lower()))
    return out


def _assignments(text, where, values="number", spec=None):
    """``a=1, b=2`` or ``a=1 b=2`` pairs; a name without ``=value`` is 0, as in XPPAUT."""
    toks = tokenize(text, where)
    p = ExprParser(toks, where)
    out = []
    while p.peek().kind != "end":
        tok = p.next()
        if tok.kind == "op" and tok.text == ",":
            continue
        if tok.kind != "name":
            raise where(f"syntax error: expected a name, got {tok.text!r}")
        if p.peek().text != "=" or p.peek().kind == "end":
            out.append((tok.text, 0.0))
            continue
        p.expect("=")
        out.append((tok.text, _const(p.parse(), where, spec)))
    return out


def _value(text, where, spec):
    return _const(parse_expression(text, where), where, spec)


def _const(node, where, spec):
    """A declaration's value: a number, or an expression of numbers, ``pi`` and numbers or
    parameters declared above."""
    import math

    from .translate import evaluate_constant

    known = {"pi": math.pi}
    if spec is not None:
        known.update(spec.numbers)
        known.update(spec.params)
    if isinstance(node, Num):
        return node.value
    if isinstance(node, Unary) and isinstance(node.operand, Num):
        return -node.operand.value if node.op == "-" else node.operand.value
    if isinstance(node, Name) and node.name not in known:
        raise where(f"unknown name {node.name!r} in a value (values must be numbers)")
    return evaluate_constant(node, known, where)
