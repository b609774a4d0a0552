"""Tokenizer and recursive-descent parser for XPPAUT expressions.

XPPAUT's operator precedence is not C's, and a file means what XPPAUT computes, so this
grammar follows XPPAUT 8's parser as measured against its engine (``xpplab``; the table is in
docs/coming-from-xppaut.md and checked by tests/test_ode.py). From tightest to loosest:

1. ``^ ** < > <= >= == !=``: one level, left-associative (``2^3^2 = 64``, ``1+2<3 = 2``);
2. unary minus (``-1<0`` is ``-(1<0)``, ``-x^2`` is ``-(x^2)``);
3. ``* / &``, left-associative;
4. ``+ - |``, left-associative.

XPPAUT rejects a unary minus after a binary operator (``2*-3``) and ``!=``; both are accepted
here with their obvious meaning (a superset: every file XPPAUT reads means the same here).
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable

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


@dataclasses.dataclass(frozen=True)
class Token:
    kind: str  # "num", "name", "op" or "end"
    text: str
    col: int


def tokenize(text: str, where: Callable[[str], ODEFileError]) -> list[Token]:
    """Split ``text`` into tokens; names are lower-cased (XPPAUT is case-insensitive)."""
    out, i = [], 0
    while i < len(text):
        m = _TOKEN.match(text, i)
        if m is None:
            raise where(f"unexpected character {text[i]!r}")
        kind = m.lastgroup
        if kind != "ws":
            tok = m.group()
            if kind == "name":
                tok = tok.lower()
                if "." in tok:  # XPPAUT names have no dots: '-.6.xhi' is a typo, say where
                    raise where(f"bad name {m.group()!r}")
            out.append(Token(kind, tok, m.start()))
        i = m.end()
    out.append(Token("end", "", len(text)))
    return out


# -- syntax tree --------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Num:
    value: float


@dataclasses.dataclass(frozen=True)
class Name:
    name: str


@dataclasses.dataclass(frozen=True)
class Call:
    name: str
    args: tuple


@dataclasses.dataclass(frozen=True)
class Unary:
    op: str  # "-" or "+"
    operand: object


@dataclasses.dataclass(frozen=True)
class Binary:
    op: str
    left: object
    right: object


@dataclasses.dataclass(frozen=True)
class If:
    cond: object
    then: object
    other: object


_TIGHT = {"^", "**", "<", ">", "<=", ">=", "==", "!="}
_MUL = {"*", "/", "&"}
_ADD = {"+", "-", "|"}


class ExprParser:
    """Parse one expression from a token list, starting at ``pos``; ``parse`` stops at the
    first token that cannot continue it (so ``par a=1 b=2`` reads item by item)."""

    def __init__(self, tokens: list[Token], where: Callable[[str], ODEFileError]):
        self.toks = tokens
        self.pos = 0
        self.where = where

    def peek(self) -> Token:
        return self.toks[self.pos]

    def next(self) -> Token:
        tok = self.toks[self.pos]
        self.pos += 1
        return tok

    def expect(self, text: str) -> Token:
        tok = self.next()
        if tok.text != text or tok.kind == "end":
            got = "end of line" if tok.kind == "end" else repr(tok.text)
            raise self.where(f"expected {text!r}, got {got}")
        return tok

    def parse(self):
        node = self._term()
        while self.peek().kind == "op" and self.peek().text in _ADD:
            op = self.next().text
            node = Binary(op, node, self._term())
        return node

    def _term(self):
        node = self._unary()
        while self.peek().kind == "op" and self.peek().text in _MUL:
            op = self.next().text
            node = Binary(op, node, self._unary())
        return node

    def _unary(self):
        tok = self.peek()
        if tok.kind == "op" and tok.text in ("-", "+"):
            self.next()
            return Unary(tok.text, self._unary())
        return self._tight()

    def _tight(self):
        node = self._primary()
        while self.peek().kind == "op" and self.peek().text in _TIGHT:
            op = self.next().text
            op = "^" if op == "**" else op
            node = Binary(op, node, self._operand())
        return node

    def _operand(self):
        # The right operand of ^ or <: a primary, or a negated one (2^-1). XPPAUT refuses the
        # latter; reading it as 2^(-1) is the only sensible meaning.
        tok = self.peek()
        if tok.kind == "op" and tok.text in ("-", "+"):
            self.next()
            return Unary(tok.text, self._operand())
        return self._primary()

    def _primary(self):
        tok = self.next()
        if tok.kind == "num":
            return Num(float(tok.text))
        if tok.kind == "op" and tok.text == "(":
            node = self.parse()
            self.expect(")")
            return node
        if tok.kind == "name":
            if tok.text == "int" and self.peek().text in ("{", "["):
                raise self.where("Volterra integrals (int{...}) are not supported")
            if tok.text == "if" and self.peek().text == "(":
                self.expect("(")
                cond = self.parse()
                self.expect(")")
                self._keyword("then")
                self.expect("(")
                then = self.parse()
                self.expect(")")
                self._keyword("else")
                self.expect("(")
                other = self.parse()
                self.expect(")")
                return If(cond, then, other)
            if self.peek().kind == "op" and self.peek().text == "(":
                self.next()
                args = []
                if self.peek().text != ")":
                    args.append(self.parse())
                    while self.peek().text == ",":
                        self.next()
                        args.append(self.parse())
                self.expect(")")
                return Call(tok.text, tuple(args))
            if self.peek().kind == "op" and self.peek().text == "[":
                raise self.where(f"arrays ({tok.text}[...]) are not supported")
            return Name(tok.text)
        got = "end of line" if tok.kind == "end" else repr(tok.text)
        raise self.where(f"syntax error: expected a number, name or '(', got {got}")

    def _keyword(self, word):
        tok = self.next()
        if tok.kind != "name" or tok.text != word:
            got = "end of line" if tok.kind == "end" else repr(tok.text)
            raise self.where(
                f"syntax error in if(...)then(...)else(...): expected {word!r}, got {got}"
            )


def parse_expression(text: str, where: Callable[[str], ODEFileError]):
    """The syntax tree of the whole of ``text``; trailing tokens are a syntax error."""
    p = ExprParser(tokenize(text, where), where)
    node = p.parse()
    tok = p.peek()
    if tok.kind != "end":
        raise where(f"syntax error: unexpected {tok.text!r}")
    return node


def names_in(node, out: set | None = None) -> set:
    """Every bare name in the tree."""
    out = set() if out is None else out
    if isinstance(node, Name):
        out.add(node.name)
    elif isinstance(node, Call):
        for a in node.args:
            names_in(a, out)
    elif isinstance(node, Unary):
        names_in(node.operand, out)
    elif isinstance(node, Binary):
        names_in(node.left, out)
        names_in(node.right, out)
    elif isinstance(node, If):
        for a in (node.cond, node.then, node.other):
            names_in(a, out)
    return out


def calls_in(node, out: set | None = None) -> set:
    """Every called function name in the tree."""
    out = set() if out is None else out
    if isinstance(node, Call):
        out.add(node.name)
        for a in node.args:
            calls_in(a, out)
    elif isinstance(node, Unary):
        calls_in(node.operand, out)
    elif isinstance(node, Binary):
        calls_in(node.left, out)
        calls_in(node.right, out)
    elif isinstance(node, If):
        for a in (node.cond, node.then, node.other):
            calls_in(a, out)
    return out
