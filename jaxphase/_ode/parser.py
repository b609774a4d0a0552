"""Read an XPPAUT .ode file into an `ODESpec`: statements, declarations, sets and options.

The statement forms follow XPPAUT 8's documented ODE-file format (``x' = f``, ``dx/dt = f``,
``par``/``init``/``number``/``aux``/``set``/``@``, ``name = expr`` fixed quantities, ``f(u, v) =
expr`` user functions, ``!name = expr`` derived parameters, ``#`` comments, ``"`` notes,
``done``), ``global`` events with resets (events.py: a reset model), arrays (arrays.py: XPPAUT's
textual expansion, evaluated as vectors) and tables (tables.py). Anything whose meaning
differs from an autonomous ODE with resets, a map (``x(t+1)=``, ``@ meth=discrete``:
map_model.py), a model with ``wiener`` noise (noise_model.py), delays (delays.py), DAEs
(dae.py) or Volterra integrals (volterra.py) is refused (Markov chains, ``export``), naming the
file, line and construct: a model
that runs with a silently different meaning is worse than one that does not load.

Values in ``par``/``init``/``number``/``x(0)=``/``set`` must be numbers: XPPAUT reads them with
C's ``atof`` (``par a=2*pi`` is 2, ``par a=1/0`` is 1), so an expression there would mean one
thing in XPPAUT and another here; it is refused, pointing at derived parameters (``!a=2*pi``).
"""

from __future__ import annotations

import dataclasses
import re

from .arrays import MAX_TOTAL_ELEMENTS, expand
from .errors import ODEFileError
from .expr import names_in, parse_expression
from .names import _declare, assignments  # noqa: F401  (re-exported: model.py reads them here)
from .volterra import extract, has_integral, strip_comment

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
    **dict.fromkeys(["t", "tab", "table", "tabular"], "table"),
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
    "markov": "markov (Markov-chain variables) is not supported",
    "export": "export (C-coded right-hand sides) is not supported",
}

#: Statements of pHtools, an add-on module for acid-base chemistry (its example files ship with
#: XPPAUT 8, whose engine does not load them: "mksol" is not an XPPAUT statement).
_PHTOOLS = frozenset({"mksol", "addtosol", "phsol"})

#: Options read from ``@`` lines; the rest (plot windows, AUTO settings, ...) are noted.
READ_OPTIONS = ("total", "dt", "trans", "meth", "t0", "tor_per", "delay")

#: XPPAUT's integration methods by the first letter of ``meth=`` (measured on XPPAUT 8: any
#: option name starting with ``meth`` sets it, ``meth=y`` is ``ymp``, ``meth=disc`` discrete,
#: and a value starting with any other letter is read as discrete).
METHODS = {
    "d": "discrete",
    "e": "euler",
    "m": "modeuler",
    "r": "rungekutta",
    "a": "adams",
    "g": "gear",
    "v": "volterra",
    "b": "backeul",
    "q": "qualrk",
    "s": "stiff",
    "c": "cvode",
    "5": "5dp",
    "8": "83dp",
    "2": "2rb",
    "y": "ymp",
}
#: The implicit (stiff) ones. CVODE is XPPAUT's BDF/Newton integrator.
STIFF_METHODS = frozenset({"gear", "backeul", "stiff", "cvode", "2rb"})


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
    option_lines: dict = dataclasses.field(default_factory=dict)  # option -> line
    history: dict = dataclasses.field(default_factory=dict)  # state -> (text, line): x(0)=f(t)
    deferred: list = dataclasses.field(default_factory=list)  # errors raised after the parse
    globals: list = dataclasses.field(default_factory=list)  # events.GlobalEvent (resets)
    blocks: list = dataclasses.field(default_factory=list)  # arrays.ArrayBlock
    tables: dict = dataclasses.field(default_factory=dict)  # name -> tables.Table
    specials: dict = dataclasses.field(default_factory=dict)  # name -> special.Special
    folds: set = dataclasses.field(default_factory=set)  # @ fold=x: variables on a circle
    algebraic: dict = dataclasses.field(default_factory=dict)  # solv name -> (guess, line)
    constraints: list = dataclasses.field(default_factory=list)  # 0 = expr: (tree, line)
    late_errors: list = dataclasses.field(default_factory=list)  # raised by translate.check
    n_elements: int = 0  # array elements expanded so far
    wieners: list = dataclasses.field(default_factory=list)  # (name, line): noise_model.py
    map_lines: list = dataclasses.field(default_factory=list)  # lines of x(t+1)=: map_model.py
    kernels: list = dataclasses.field(default_factory=list)  # volterra.Kernel: int{...}
    integral_eqs: dict = dataclasses.field(default_factory=dict)  # u(t)= / volt u=: name -> line

    def error(self, line, message, construct=None) -> ODEFileError:
        return ODEFileError(self.file, line, message, construct)


_ID = r"[A-Za-z_][A-Za-z0-9_]*"
_RE_DERIVED = re.compile(rf"^!\s*({_ID})\s*=(?!=)(.*)$")
_RE_PRIME = re.compile(rf"^({_ID})\s*'\s*=(?!=)(.*)$")
_RE_DDT = re.compile(rf"^d({_ID})\s*/\s*dt\s*=(?!=)(.*)$", re.IGNORECASE)
_RE_MAP = re.compile(rf"^({_ID})\s*\(\s*t\s*\+\s*1\s*\)\s*=(?!=)", re.IGNORECASE)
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
        # An inline '#' starts a comment (no expression contains one, but int{K#u} does:
        # volterra.py).
        s = strip_comment(s).strip()
        if not s:
            continue
        if s.startswith("%"):
            raise spec.error(line, "%[a..b] ... % for-loop blocks are not supported", "array")
        where = _where(spec, line)
        expanded, block = expand(s, where)
        if len(expanded) > 1 and has_integral(s):
            raise where("int{...} in an array line is not supported", "volterra")
        if len(expanded) > 1 and _KEYWORDS.get(s.split(None, 1)[0].lower()) == "global":
            raise where(
                "array assignments in a global (x[0..n]=...) are not supported (XPPAUT makes "
                "one event per element)",
                "array",
            )
        if len(expanded) > 1:
            spec.n_elements += len(expanded)
            if spec.n_elements > MAX_TOTAL_ELEMENTS:
                raise where(
                    f"the file's arrays expand to more than {MAX_TOTAL_ELEMENTS} elements",
                    "array",
                )
        for s_k in expanded:
            _statement(spec, line, s_k, ignored_options)
            if spec.options.get("__done__"):
                break
        if block is not None:
            block.line = line
            block.tree = parse_expression(block.text, where, template=True)
            spec.blocks.append(block)
        if spec.options.pop("__done__", None):
            ended = True
            break
    if spec.deferred:
        raise spec.deferred[0]
    if not ended:
        spec.notes.append("no 'done' line (read to the end of the file)")
    if ignored_options:
        spec.notes.append("ignored @ options: " + ", ".join(dict.fromkeys(ignored_options)))
    if not spec.states:
        raise spec.error(None, "no differential equations (x' = ... or dx/dt = ...) found")
    return spec


def _where(spec, line):
    def where(msg, construct=None):
        return spec.error(line, msg, construct)

    return where


def _statement(spec: ODESpec, line: int, s: str, ignored_options: list) -> None:
    def where(msg, construct=None):
        return spec.error(line, msg, construct)

    if s.startswith("@"):
        for k, v in _options(s[1:], where):
            if k.startswith("meth"):
                try:
                    k, v = "meth", method_name(k, v, where)
                except ODEFileError as e:
                    # An unknown method: refused after the whole file is read, so that a
                    # construct of its own (export, table...) is named first where there is one.
                    spec.deferred.append(e)
                    continue
            if k == "fold":
                # Read for a one-variable file (a phase on a circle); load_ode notes it as
                # ignored elsewhere.
                spec.folds.add(v)
                continue
            if k in READ_OPTIONS:
                spec.options[k] = v
                spec.option_lines[k] = line
            else:
                ignored_options.append(k)
        return
    had_integral = has_integral(s)
    if had_integral:  # int{...}: a placeholder name per integral (volterra.py)
        s = extract(spec, line, s, where)
    if _RE_DAE.match(s):
        from .dae import parse_constraint

        parse_constraint(spec, line, s, where)
        return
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
    m = _RE_MAP.match(s)
    if m:  # x(t+1) = f: a map (XPPAUT iterates the file then, whatever its meth): map_model.py
        name = m.group(1).lower()
        _declare(spec, line, name, "state variable")
        spec.states.append((name, parse_expression(s[m.end() :], where), line))
        spec.map_lines.append(line)
        return
    m = _RE_VOLT.match(s)
    if m and had_integral:
        # x(t) = ... int{...}: a Volterra equation (volterra.py). Without int{}, f(t) = ... is
        # a function of t.
        _integral_equation(spec, line, m.group(1).lower(), s[m.end() :], where)
        return
    m = _RE_INIT.match(s)
    if m:
        name, text = m.group(1).lower(), m.group(2).strip()
        if not _NUMBER.fullmatch(text) and "t" in names_in(parse_expression(text, where)):
            # x(0) = 1 - t: XPPAUT's initial function (the history of a delay equation on
            # [-tau, 0]). Refused by check(), after the delay itself has been looked for, so
            # the message names the delay.
            spec.history[name] = (text, line)
            return
        try:
            spec.init[name] = (number(name, text, where), line)
        except ODEFileError as e:
            # Raised by check() after the equations are checked, so that a construct of the
            # file's own (del_shft, delay...) is named first where there is one.
            spec.late_errors.append(e)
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
        hint = next(
            (
                kind
                for spelling, kind in _KEYWORDS.items()
                if (len(spelling) >= 3 and word.startswith(spelling))
                or (len(word) >= 2 and spelling.startswith(word))
            ),
            None,
        )
        if hint is not None:
            raise where(
                f"unknown statement {_short(word)!r} (XPPAUT may read it as {hint!r} by its "
                f"first letter: write {hint!r})",
                "statement",
            )
        if word in _PHTOOLS:
            raise where(
                f"{word!r} is a statement of pHtools (an add-on module for acid-base chemistry: "
                "mksol, addtosol, pHsol), not of XPPAUT's .ode format; XPPAUT does not load "
                "the file either",
                "pHtools",
            )
        raise where(f"unknown statement {_short(word)!r}", "statement")
    if kind in _REFUSED:
        raise where(_REFUSED[kind], kind)
    if kind == "volterra":  # volt u = f(t) + int{...}: an integral equation (volterra.py)
        m = re.match(rf"^({_ID})\s*=(?!=)(.*)$", rest.strip())
        if not m:
            raise where("syntax error: expected 'volt name = expression'", "volterra")
        _integral_equation(spec, line, m.group(1).lower(), m.group(2), where)
        return
    if kind == "dae":
        from .dae import parse_solv

        parse_solv(spec, line, rest, where)
        return
    if kind == "table":
        from .tables import parse_table

        tab = parse_table(spec, line, rest, where, number)
        _declare(spec, line, tab.name, "table")
        spec.tables[tab.name] = tab
        return
    if kind == "special":
        from .special import parse_special

        parse_special(spec, line, rest, where)
        return
    if kind == "global":
        from .events import parse_global

        parse_global(spec, line, rest, where)
        return
    if kind == "done":
        spec.options["__done__"] = "1"
        return
    if kind == "wiener":  # noise_model.py: an SDE
        names = [w for w in re.split(r"[,\s]+", rest.strip()) if w]
        if not names:
            raise where("syntax error: expected 'wiener name'", "wiener")
        for name in names:
            if not re.fullmatch(_ID, name):
                raise where(f"bad wiener name {_short(name)!r}", "wiener")
            _declare(spec, line, name.lower(), "wiener")
            spec.wieners.append((name.lower(), line))
        return
    if kind in ("par", "number"):
        target = spec.params if kind == "par" else spec.numbers
        for k, v in assignments(rest, where):
            _declare(spec, line, k, "parameter" if kind == "par" else "number")
            target[k] = number(k, v, where, kind)
        return
    if kind == "init":
        for k, v in assignments(rest, where):
            spec.init[k] = (number(k, v, where), line)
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


def _integral_equation(spec, line, name, text, where):
    _declare(spec, line, name, "state variable")
    spec.states.append((name, parse_expression(text, where), line))
    spec.integral_eqs[name] = line


def _short(s: str, n: int = 40) -> str:
    return s if len(s) <= n else s[: n - 3] + "..."


def method_name(key: str, value: str, where) -> str:
    """XPPAUT's method for ``meth=value`` (by its first letter, as XPPAUT reads it;
    ``"discrete"`` makes the file a map, map_model.py); a letter XPPAUT would read as discrete
    without meaning it is refused."""
    name = METHODS.get(value[:1].lower())
    if name is None:
        raise where(
            f"@ {key}={_short(value)}: unknown method (XPPAUT would iterate the file as a "
            "discrete map); use one of " + ", ".join(sorted(set(METHODS.values()) - {"discrete"})),
            "meth",
        )
    return name


def _options(text, where):
    """``@ total=100, dt=.05 axes=3d``: (name, value text) pairs.

    Split without backtracking regular expressions (a hostile line of spaces must not take
    quadratic time): items separated by commas or blanks, ``a = 1`` regrouped."""
    items = [it for it in re.split(r"[,\s]+", text) if it]
    merged: list[str] = []
    for it in items:
        if merged and (merged[-1].endswith("=") or it.startswith("=")):
            merged[-1] += it
        else:
            merged.append(it)
    out = []
    for item in merged:
        m = _RE_OPTION.fullmatch(item)
        if not m:
            raise where(f"syntax error in @ options: {_short(item)!r}")
        out.append((m.group(1).lower(), m.group(2).lower()))
    return out


_RE_OPTION = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)=([^=\s]+)")
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


def number(name: str, text: str, where, kind: str = "value") -> float:
    """A declaration's value: a number literal, finite. ``kind`` ("par" for parameters) picks
    the advice in the error."""
    if not _NUMBER.fullmatch(text):
        lead = _NUMBER.match(text)
        xpp = lead.group() if lead else "0"
        advice = (
            f"for a computed parameter write a derived one, !{name} = {_short(text)}"
            if kind == "par"
            else "write the number"
        )
        raise where(
            f"the value of {name!r} must be a number, got {_short(text)!r} (XPPAUT would read "
            f"{xpp} and ignore the rest); {advice}",
            "value",
        )
    v = float(text)
    if v != v or v in (float("inf"), float("-inf")):
        raise where(f"the value of {name!r} is not a finite number: {_short(text)!r}", "value")
    return v
