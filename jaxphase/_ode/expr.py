"""Tokenizer and parser for XPPAUT expressions, iterative (no Python recursion).

XPPAUT's operator precedence is not C's, and a file means what XPPAUT computes, so this
grammar follows XPPAUT 8's parser as measured against its engine (``xpplab``; the table is in
docs/coming-from-xppaut.md and checked by tests/test_ode.py). From tightest to loosest:

1. ``^ ** < > <= >= == !=``: one level, left-associative (``2^3^2 = 64``, ``1+2<3 = 2``);
2. unary minus (``-1<0`` is ``-(1<0)``, ``-x^2`` is ``-(x^2)``);
3. ``* / &``, left-associative;
4. ``+ - |``, left-associative.

XPPAUT rejects a unary minus after a binary operator (``2*-3``) and ``!=``; both are accepted
here with their obvious meaning (a superset: every file XPPAUT reads means the same here). A
sign right after ``^`` or a comparison binds to the next operand alone (``2^-1^2`` is
``(2^(-1))^2``).

.ode files are untrusted input, so nothing here recurses: the parser is an operator-precedence
(shunting-yard) parser with explicit stacks, and the tree walkers keep their own stacks. 300
nested parentheses, a 2000-term sum or an expression 10^5 levels deep parse in linear time;
sizes are bounded where the model is built (translate.py's expansion budget).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator

from .errors import ODEFileError

# -- tokens -------------------------------------------------------------------------------------

_TOKEN = re.compile(
    r"""
    (?P<ws>\s+)
  | (?P<num>(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)
  | (?P<name>[A-Za-z_][A-Za-z0-9_.]*)
  | (?P<op>\*\*|<=|>=|==|!=|[-+*/^<>&|(),{}\[\]=~!'])
    """,
    re.VERBOSE,
)


class Token:
    __slots__ = ("kind", "text", "col")

    def __init__(self, kind: str, text: str, col: int):
        self.kind = kind  # "num", "name", "op" or "end"
        self.text = text
        self.col = col

    def __repr__(self):
        return f"Token({self.kind!r}, {self.text!r}, {self.col})"


def tokenize(text: str, where: Callable[[str], ODEFileError]) -> list[Token]:
    """Split ``text`` into tokens; names are lower-cased (XPPAUT is case-insensitive)."""
    out, i = [], 0
    while i < len(text):
        m = _TOKEN.match(text, i)
        if m is None:
            raise where(f"unexpected character {text[i]!r}", "syntax")
        kind = m.lastgroup
        if kind != "ws":
            tok = m.group()
            if kind == "name":
                tok = tok.lower()
                if "." in tok:  # XPPAUT names have no dots: '-.6.xhi' is a typo, say where
                    raise where(f"bad name {_short(m.group())!r}")
            out.append(Token(kind, tok, m.start()))
        i = m.end()
    out.append(Token("end", "", len(text)))
    return out


def _short(s: str, n: int = 40) -> str:
    return s if len(s) <= n else s[: n - 3] + "..."


# -- syntax tree --------------------------------------------------------------------------------
# Plain classes compared by identity: the default dataclass __eq__/__hash__/__repr__ recurse,
# and a 2000-term sum is a tree 2000 deep.


class Node:
    __slots__ = ()

    def __repr__(self):
        return f"<{type(self).__name__} {to_text(self, 60)}>"


class Num(Node):
    __slots__ = ("value",)

    def __init__(self, value: float):
        self.value = value


class Name(Node):
    __slots__ = ("name",)

    def __init__(self, name: str):
        self.name = name


class Call(Node):
    __slots__ = ("name", "args")

    def __init__(self, name: str, args: tuple):
        self.name = name
        self.args = args


class Unary(Node):
    __slots__ = ("op", "operand")

    def __init__(self, op: str, operand):
        self.op = op  # "-" or "+"
        self.operand = operand


class Binary(Node):
    __slots__ = ("op", "left", "right")

    def __init__(self, op: str, left, right):
        self.op = op
        self.left = left
        self.right = right


class If(Node):
    __slots__ = ("cond", "then", "other")

    def __init__(self, cond, then, other):
        self.cond = cond
        self.then = then
        self.other = other


class Index(Node):
    """``x[j+1]`` in an array line's template: the name ``x`` followed by the index (XPPAUT's
    textual expansion: ``x21`` at j = 20). ``index(k)`` is ``scale * k + offset``."""

    __slots__ = ("base", "scale", "offset")

    def __init__(self, base: str, scale: int, offset: int):
        self.base = base
        self.scale = scale
        self.offset = offset

    def index(self, k):
        return self.scale * k + self.offset


class JNum(Node):
    """``[j+1]`` standing alone in an array line's template: the number ``index(k)``."""

    __slots__ = ("scale", "offset")

    def __init__(self, scale: int, offset: int):
        self.scale = scale
        self.offset = offset

    def index(self, k):
        return self.scale * k + self.offset


class IPrime(Node):
    """``i'``, the index of the enclosing ``sum(i1,i2)of(...)``."""

    __slots__ = ()


class Sum(Node):
    """``sum(lo, hi)of(body)``: ``body`` summed over integer ``i'`` from ``lo`` to ``hi``."""

    __slots__ = ("lo", "hi", "body")

    def __init__(self, lo, hi, body):
        self.lo = lo
        self.hi = hi
        self.body = body


class Shift(Node):
    """``shift(x, k)``: the variable ``k`` places after ``x`` in XPPAUT's variable table
    (states in file order, then fixed quantities in file order). ``targets`` (the names it
    can reach) is filled in by translate.check."""

    __slots__ = ("base", "offset", "targets")

    def __init__(self, base: str, offset):
        self.base = base
        self.offset = offset
        self.targets = frozenset()


def children(node) -> tuple:
    """A node's operands, in evaluation order."""
    if isinstance(node, Binary):
        return (node.left, node.right)
    if isinstance(node, Unary):
        return (node.operand,)
    if isinstance(node, Call):
        return node.args
    if isinstance(node, If):
        return (node.cond, node.then, node.other)
    if isinstance(node, Sum):
        return (node.lo, node.hi, node.body)
    if isinstance(node, Shift):
        return (node.offset,)
    return ()


def walk(node) -> Iterator:
    """Every node of the tree (pre-order, iterative)."""
    stack = [node]
    while stack:
        n = stack.pop()
        yield n
        stack.extend(reversed(children(n)))


def postorder(node) -> Iterator:
    """Every node after its operands (iterative)."""
    stack = [(node, False)]
    while stack:
        n, done = stack.pop()
        if done:
            yield n
            continue
        stack.append((n, True))
        for c in reversed(children(n)):
            stack.append((c, False))


def size(node) -> int:
    """The number of nodes."""
    return sum(1 for _ in walk(node))


def names_in(node, out: set | None = None) -> set:
    """Every bare name in the tree."""
    out = set() if out is None else out
    out.update(n.name for n in walk(node) if isinstance(n, Name))
    return out


def calls_in(node, out: set | None = None) -> set:
    """Every called function name in the tree."""
    out = set() if out is None else out
    out.update(n.name for n in walk(node) if isinstance(n, Call))
    return out


_PREC_TEXT = {"+": 1, "-": 1, "|": 1, "*": 2, "/": 2, "&": 2}


def to_text(node, limit: int = 80) -> str:
    """The expression as text (fully parenthesised where needed), cut at ``limit`` chars."""
    parts: list[str] = []
    total = 0
    stack: list = [node]
    while stack and total <= limit:
        n = stack.pop()
        if isinstance(n, str):
            s = n
        elif isinstance(n, Num):
            s = repr(n.value)
            s = s[:-2] if s.endswith(".0") else s
        elif isinstance(n, Name):
            s = n.name
        elif isinstance(n, Unary):
            s = "(" + n.op
            stack.extend([")", n.operand])
        elif isinstance(n, Binary):
            s = ""
            stack.extend([")", n.right, n.op, n.left, "("])
        elif isinstance(n, Call):
            s = n.name + "("
            stack.append(")")
            for k, a in enumerate(reversed(n.args)):
                stack.append(a)
                if k < len(n.args) - 1:
                    stack.append(",")
        elif isinstance(n, If):
            s = "if("
            stack.extend([")", n.other, ")else(", n.then, ")then(", n.cond])
        elif isinstance(n, Sum):
            s = "sum("
            stack.extend([")", n.body, ")of(", n.hi, ",", n.lo])
        elif isinstance(n, Shift):
            s = f"shift({n.base},"
            stack.extend([")", n.offset])
        elif isinstance(n, IPrime):
            s = "i'"
        elif isinstance(n, (Index, JNum)):
            base = n.base if isinstance(n, Index) else ""
            op = "*" if n.scale != 1 else ("+" if n.offset >= 0 else "-")
            num = n.scale if n.scale != 1 else abs(n.offset)
            s = f"{base}[j{op}{num}]" if num else f"{base}[j]"
        else:  # pragma: no cover
            s = "?"
        parts.append(s)
        total += len(s)
    out = "".join(parts)
    return out if len(out) <= limit and not stack else out[: limit - 3] + "..."


# -- parser -------------------------------------------------------------------------------------

_TIGHT = {"^", "**", "<", ">", "<=", ">=", "==", "!="}
_MUL = {"*", "/", "&"}
_ADD = {"+", "-", "|"}
_BINARY_PREC = {**dict.fromkeys(_ADD, 1), **dict.fromkeys(_MUL, 2), **dict.fromkeys(_TIGHT, 4)}
_PREFIX = 3  # a sign: looser than ^ and comparisons, tighter than * / &
_PREFIX_TIGHT = 5  # a sign right after ^ or a comparison: binds to the next operand alone


def _got(tok: Token) -> str:
    return "end of line" if tok.kind == "end" else repr(_short(tok.text))


class _Group:
    """An open parenthesis on the operator stack: plain, a call's, or one of if()then()else()."""

    __slots__ = ("kind", "name", "nargs", "out_base", "stage")

    def __init__(self, kind, name=None, out_base=0):
        self.kind = kind  # "paren", "call", "if" or "sumof"
        self.name = name
        self.nargs = 0
        self.out_base = out_base  # len(out) when the group opened
        self.stage = 0  # if: 0 condition, 1 then, 2 else


_RE_J = re.compile(r"\s*(?:([-+*])\s*(\d+))?\s*")
_RE_LIT = re.compile(r"\s*(\d+)\s*")


def parse_index(inner: str, where: Callable[[str], ODEFileError]):
    """The text between ``[`` and ``]``, as XPPAUT's textual array expansion reads it:
    ``("j", scale, offset)`` for ``j``, ``j+n``, ``j-n``, ``j*n`` (XPPAUT's ``subsk``: the index
    is ``k + n``, ``k - n`` or ``n k`` at element k), ``("lit", n)`` for a number. Anything
    else is refused: XPPAUT reads it by ``atoi`` (``x[n]`` is ``x0``, ``[j*2+1]`` is 21 k)."""
    if inner[:1] == "j":
        m = _RE_J.fullmatch(inner[1:])
        if m is None:
            raise where(
                f"array index [{_short(inner)}] is not j, j+n, j-n or j*n (XPPAUT reads the "
                "digits after the last sign and ignores the rest)",
                "array",
            )
        op, n = m.group(1), int(m.group(2) or 0)
        if op == "*":
            return ("j", n, 0)
        return ("j", 1, -n if op == "-" else n)
    m = _RE_LIT.fullmatch(inner)
    if m is None:
        raise where(
            f"array index [{_short(inner)}] must be a non-negative integer or j+n (XPPAUT "
            "would read it with atoi, as 0 for a name)",
            "array",
        )
    return ("lit", int(m.group(1)))


def parse_expression(text: str, where: Callable[[str], ODEFileError], template: bool = False):
    """The syntax tree of the whole of ``text``; trailing tokens are a syntax error.

    ``template``: the text is an array line's template (``x[1..n]' = ...`` with the range
    replaced by ``[j]``): ``x[j+1]`` is an `Index` and ``[j]`` a `JNum`. Elsewhere a ``[j]`` is
    an error, and a literal index is XPPAUT's name concatenation (``x[3]`` is ``x3``)."""
    toks = tokenize(text, where)
    sum_depth = 0

    def bracket(lb):
        """(index spec, position after ']') for the '[' token at ``lb``."""
        rb = lb + 1
        while toks[rb].kind != "end" and toks[rb].text != "]":
            if toks[rb].text == "[":
                raise where("nested '[' in an array index", "array")
            rb += 1
        if toks[rb].kind == "end":
            raise where("array index without ']'", "array")
        spec = parse_index(text[toks[lb].col + 1 : toks[rb].col], where)
        if spec[0] == "j" and not template:
            raise where("[j] outside an array line (x[1..n]...)", "array")
        nxt = toks[rb + 1]
        if nxt.kind in ("name", "num") and nxt.col == toks[rb].col + 1:
            raise where(
                f"a name or number right after ']' ({_short(text[toks[lb].col : nxt.col + 8])}"
                "): XPPAUT would glue them into one name; put an operator between",
                "array",
            )
        return spec, rb + 1

    out: list = []  # operands
    ops: list = []  # ("bin", op, prec) | ("pre", op, prec) | _Group
    pos = 0
    expect_operand = True
    tight_context = False  # the next sign follows ^ or a comparison

    def reduce_top():
        kind = ops.pop()
        if kind[0] == "bin":
            b = out.pop()
            a = out.pop()
            out.append(Binary("^" if kind[1] == "**" else kind[1], a, b))
        else:
            out.append(Unary(kind[1], out.pop()))

    def reduce_while(prec):
        while ops and not isinstance(ops[-1], _Group) and ops[-1][2] >= prec:
            reduce_top()

    def expect_text(text_):
        nonlocal pos
        tok = toks[pos]
        if tok.text != text_ or tok.kind == "end":
            raise where(f"expected {text_!r}, got {_got(tok)}", "syntax")
        pos += 1

    while True:
        tok = toks[pos]
        if expect_operand:
            pos += 1
            if tok.kind == "op" and tok.text in ("-", "+"):
                ops.append(("pre", tok.text, _PREFIX_TIGHT if tight_context else _PREFIX))
                continue
            tight_context = False
            if tok.kind == "num":
                out.append(Num(float(tok.text)))
                expect_operand = False
            elif tok.kind == "op" and tok.text == "(":
                ops.append(_Group("paren", out_base=len(out)))
            elif tok.kind == "op" and tok.text == "[":
                spec, pos = bracket(pos - 1)
                out.append(JNum(spec[1], spec[2]) if spec[0] == "j" else Num(float(spec[1])))
                expect_operand = False
            elif tok.kind == "name" and tok.text == "i" and toks[pos].text == "'":
                if sum_depth == 0:
                    raise where("i' outside sum(i1,i2)of(...)", "sum")
                pos += 1
                out.append(IPrime())
                expect_operand = False
            elif tok.kind == "name":
                nxt = toks[pos]
                if tok.text == "int" and nxt.text in ("{", "["):
                    raise where(
                        "int{...} is not supported here (Volterra integrals are read in the "
                        "equations and fixed quantities of a line)",
                        "volterra",
                    )
                if nxt.kind == "op" and nxt.text == "(":
                    pos += 1
                    if tok.text == "if":
                        ops.append(_Group("if", out_base=len(out)))
                    else:
                        g = _Group("call", tok.text, out_base=len(out))
                        ops.append(g)
                        if toks[pos].kind == "op" and toks[pos].text == ")":
                            pos += 1  # f(): no arguments
                            ops.pop()
                            out.append(Call(tok.text, ()))
                            expect_operand = False
                elif nxt.kind == "op" and nxt.text == "[":
                    spec, pos = bracket(pos)
                    if spec[0] == "j":
                        out.append(Index(tok.text, spec[1], spec[2]))
                    else:
                        out.append(Name(f"{tok.text}{spec[1]}"))
                    expect_operand = False
                else:
                    out.append(Name(tok.text))
                    expect_operand = False
            else:
                raise where(
                    f"syntax error: expected a number, name or '(', got {_got(tok)}", "syntax"
                )
            continue
        # after an operand: a binary operator, ',' or ')' or the end
        if tok.kind == "op" and tok.text in _BINARY_PREC:
            pos += 1
            prec = _BINARY_PREC[tok.text]
            reduce_while(prec)
            ops.append(("bin", tok.text, prec))
            expect_operand = True
            tight_context = prec == 4
            continue
        if tok.kind == "op" and tok.text in (",", ")"):
            reduce_while(0)
            if not ops:
                raise where(f"syntax error: unexpected {tok.text!r}", "syntax")
            g = ops[-1]
            pos += 1
            if tok.text == ",":
                if g.kind != "call":
                    raise where("syntax error: unexpected ','", "syntax")
                g.nargs += 1
                expect_operand = True
                continue
            ops.pop()
            if g.kind == "paren":
                pass  # the operand stays on top
            elif g.kind == "call":
                k = g.nargs + 1
                args = tuple(out[-k:])
                del out[-k:]
                if g.name == "sum":
                    if k != 2 or toks[pos].text != "of" or toks[pos + 1].text != "(":
                        raise where("expected sum(i1,i2)of(expression)", "sum")
                    if sum_depth:
                        raise where("nested sum(...)of(...) is not supported", "sum")
                    pos += 2
                    sg = _Group("sumof", out_base=len(out))
                    sg.name = args
                    ops.append(sg)
                    sum_depth += 1
                    expect_operand = True
                    continue
                if g.name == "shift":
                    if k != 2 or not isinstance(args[0], Name):
                        raise where("expected shift(variable, offset)", "shift")
                    out.append(Shift(args[0].name, args[1]))
                else:
                    out.append(Call(g.name, args))
            elif g.kind == "sumof":
                sum_depth -= 1
                out.append(Sum(g.name[0], g.name[1], out.pop()))
            else:  # if(...)then(...)else(...)
                if g.stage < 2:
                    word = "then" if g.stage == 0 else "else"
                    w = toks[pos]
                    if w.kind != "name" or w.text != word:
                        raise where(
                            "syntax error in if(...)then(...)else(...): expected "
                            f"{word!r}, got {_got(w)}",
                            "syntax",
                        )
                    pos += 1
                    expect_text("(")
                    g.stage += 1
                    ops.append(g)
                    expect_operand = True
                    continue
                other = out.pop()
                then = out.pop()
                cond = out.pop()
                out.append(If(cond, then, other))
            continue
        if tok.kind == "end":
            reduce_while(0)
            if ops:
                raise where("expected ')', got end of line", "syntax")
            assert len(out) == 1
            return out[0]
        raise where(f"syntax error: unexpected {_got(tok)}", "syntax")
