"""A whitelist parser for user-written curve expressions.

Scenario files carry implicit functions such as ``"0.5*x**4 - 0.6*x**2*y**2 + 0.3*y**4 - 1"``.
That text comes from users, so it is never handed to ``eval``, ``exec`` or a computer-algebra
``sympify``: this module tokenizes it, parses it with a small recursive-descent grammar and
builds a tree of plain tuples, which :func:`to_casadi` turns into a CasADi symbolic expression.
Anything outside the grammar is refused with an :class:`ExpressionError` that names what was
refused and where.

Grammar (``**`` binds tighter than unary minus, and is right-associative, as in Python)::

    expr    := term (('+' | '-') term)*
    term    := unary (('*' | '/') unary)*
    unary   := ('-' | '+') unary | power
    power   := atom ('**' unary)?
    atom    := NUMBER | NAME | NAME '(' expr (',' expr)* ')' | '(' expr ')'
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Callable, Iterable, Mapping

import casadi as ca

__all__ = [
    "ExpressionError",
    "Expression",
    "parse",
    "to_casadi",
    "FUNCTIONS",
    "CONSTANTS",
    "MAX_LENGTH",
    "MAX_DEPTH",
]

#: Longest expression accepted, in characters.
MAX_LENGTH = 10000  # as every text a user writes (params.MAX_TEXT, docs/reference/limits.md)
#: Deepest nesting of the parse tree accepted (parentheses, unary signs, calls).
MAX_DEPTH = 100
#: Largest absolute value of a literal exponent (``x**400`` overflows doubles near |x| = 6).
MAX_LITERAL_EXPONENT = 64.0

#: Functions a user may call: name -> (arity, CasADi implementation).
FUNCTIONS: dict[str, tuple[int, Callable[..., ca.SX]]] = {
    "sin": (1, ca.sin),
    "cos": (1, ca.cos),
    "tan": (1, ca.tan),
    "asin": (1, ca.asin),
    "acos": (1, ca.acos),
    "atan": (1, ca.atan),
    "sinh": (1, ca.sinh),
    "cosh": (1, ca.cosh),
    "tanh": (1, ca.tanh),
    "exp": (1, ca.exp),
    "log": (1, ca.log),
    "sqrt": (1, ca.sqrt),
    "abs": (1, ca.fabs),
    "atan2": (2, ca.atan2),
}

#: Named constants a user may write.
CONSTANTS: dict[str, float] = {"pi": math.pi}


class ExpressionError(ValueError):
    """A user expression was refused; the message names what and where (1-based column)."""


# Node kinds of the parse tree: ("num", value) | ("var", name) | ("neg", node)
# | ("bin", op, left, right) | ("call", name, (args...)).
Node = tuple

_TOKEN = re.compile(
    r"""
    (?P<space>\s+)
  | (?P<number>(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)
  | (?P<name>[A-Za-z_][A-Za-z_0-9]*)
  | (?P<op>\*\*|[-+*/(),])
    """,
    re.VERBOSE,
)


@dataclass(frozen=True)
class _Token:
    kind: str  # "number" | "name" | "op" | "end"
    text: str
    column: int  # 1-based


def _tokenize(text: str) -> list[_Token]:
    tokens: list[_Token] = []
    position = 0
    while position < len(text):
        match = _TOKEN.match(text, position)
        if match is None:
            char = text[position]
            hint = " (use ** for powers)" if char == "^" else ""
            raise ExpressionError(f"refused {char!r} at column {position + 1}: not allowed{hint}")
        kind = match.lastgroup
        if kind != "space":
            tokens.append(_Token(kind, match.group(), position + 1))
        position = match.end()
    tokens.append(_Token("end", "", len(text) + 1))
    return tokens


class _Parser:
    def __init__(self, tokens: list[_Token], variables: frozenset[str]):
        self.tokens = tokens
        self.index = 0
        self.variables = variables
        self.depth = 0

    # -- helpers -------------------------------------------------------------------------
    @property
    def current(self) -> _Token:
        return self.tokens[self.index]

    def _advance(self) -> _Token:
        token = self.tokens[self.index]
        self.index += 1
        return token

    def _expect(self, text: str) -> None:
        token = self.current
        if token.kind != "op" or token.text != text:
            found = "end of expression" if token.kind == "end" else repr(token.text)
            raise ExpressionError(f"expected {text!r} at column {token.column}, found {found}")
        self._advance()

    def _enter(self) -> None:
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise ExpressionError(f"refused: nested deeper than {MAX_DEPTH} levels")

    def _leave(self) -> None:
        self.depth -= 1

    # -- grammar -------------------------------------------------------------------------
    def parse(self) -> Node:
        if self.current.kind == "end":
            raise ExpressionError("refused: empty expression")
        node = self.expr()
        if self.current.kind != "end":
            token = self.current
            raise ExpressionError(f"refused {token.text!r} at column {token.column}: unexpected")
        return node

    def expr(self) -> Node:
        self._enter()
        node = self.term()
        while self.current.kind == "op" and self.current.text in "+-":
            op = self._advance().text
            node = ("bin", op, node, self.term())
        self._leave()
        return node

    def term(self) -> Node:
        node = self.unary()
        while self.current.kind == "op" and self.current.text in ("*", "/"):
            op = self._advance().text
            node = ("bin", op, node, self.unary())
        return node

    def unary(self) -> Node:
        if self.current.kind == "op" and self.current.text in "+-":
            op = self._advance().text
            self._enter()
            operand = self.unary()
            self._leave()
            return ("neg", operand) if op == "-" else operand
        return self.power()

    def power(self) -> Node:
        base = self.atom()
        if self.current.kind == "op" and self.current.text == "**":
            token = self._advance()
            self._enter()
            exponent = self.unary()
            self._leave()
            literal = _literal_value(exponent)
            if literal is not None and abs(literal) > MAX_LITERAL_EXPONENT:
                raise ExpressionError(
                    f"refused exponent {literal:g} at column {token.column}: "
                    f"magnitude above {MAX_LITERAL_EXPONENT:g}"
                )
            return ("bin", "**", base, exponent)
        return base

    def atom(self) -> Node:
        token = self.current
        if token.kind == "number":
            self._advance()
            value = float(token.text)
            if not math.isfinite(value):
                raise ExpressionError(f"refused {token.text!r} at column {token.column}: not finite")
            return ("num", value)
        if token.kind == "name":
            self._advance()
            name = token.text
            if self.current.kind == "op" and self.current.text == "(":
                return self._call(name, token)
            if name in self.variables:
                return ("var", name)
            if name in CONSTANTS:
                return ("num", CONSTANTS[name])
            if name in FUNCTIONS:
                raise ExpressionError(f"refused {name!r} at column {token.column}: function without '('")
            allowed = ", ".join(sorted(self.variables))
            raise ExpressionError(
                f"refused {name!r} at column {token.column}: unknown name (variables here: {allowed})"
            )
        if token.kind == "op" and token.text == "(":
            self._advance()
            self._enter()
            node = self.expr()
            self._leave()
            self._expect(")")
            return node
        found = "end of expression" if token.kind == "end" else repr(token.text)
        raise ExpressionError(f"refused {found} at column {token.column}: expected a number, name or '('")

    def _call(self, name: str, token: _Token) -> Node:
        if name not in FUNCTIONS:
            raise ExpressionError(f"refused {name!r} at column {token.column}: unknown function")
        arity, _ = FUNCTIONS[name]
        self._expect("(")
        self._enter()
        args = [self.expr()]
        while self.current.kind == "op" and self.current.text == ",":
            self._advance()
            args.append(self.expr())
        self._leave()
        self._expect(")")
        if len(args) != arity:
            raise ExpressionError(
                f"refused {name!r} at column {token.column}: takes {arity} argument(s), got {len(args)}"
            )
        return ("call", name, tuple(args))


def _literal_value(node: Node) -> float | None:
    """The value of a literal (possibly negated) number node, else None."""
    if node[0] == "num":
        return node[1]
    if node[0] == "neg":
        inner = _literal_value(node[1])
        return None if inner is None else -inner
    return None


def _children(node: Node) -> tuple:
    kind = node[0]
    if kind == "neg":
        return (node[1],)
    if kind == "bin":
        return (node[2], node[3])
    if kind == "call":
        return node[2]
    return ()


def _tree_depth(tree: Node) -> int:
    """Depth of the parse tree, computed without recursion (long chains like x+x+...+x)."""
    deepest, stack = 0, [(tree, 1)]
    while stack:
        node, depth = stack.pop()
        deepest = max(deepest, depth)
        stack.extend((child, depth + 1) for child in _children(node))
    return deepest


def _variables_in(node: Node) -> set[str]:
    if node[0] == "var":
        return {node[1]}
    return set().union(*(_variables_in(child) for child in _children(node)))


@dataclass(frozen=True)
class Expression:
    """A parsed, validated expression: its source text and its parse tree."""

    text: str
    tree: Node
    variables: frozenset[str]  # the variables that were allowed
    used: frozenset[str]  # the variables that occur

    def to_casadi(self, symbols: Mapping[str, ca.SX]) -> ca.SX:
        return to_casadi(self.tree, symbols)


def parse(text: str, variables: Iterable[str] = ("x", "y")) -> Expression:
    """Parse user text into an :class:`Expression`, refusing anything outside the grammar.

    ``variables`` are the free symbols allowed (``x y`` for planar curves; ``x y z t`` for
    time-varying 3-D surfaces).
    """
    if not isinstance(text, str):
        raise ExpressionError(f"refused: expected a string, got {type(text).__name__}")
    if len(text) > MAX_LENGTH:
        raise ExpressionError(f"refused: longer than {MAX_LENGTH} characters")
    allowed = frozenset(variables)
    tree = _Parser(_tokenize(text), allowed).parse()
    if _tree_depth(tree) > MAX_DEPTH:
        raise ExpressionError(f"refused: more than {MAX_DEPTH} operations chained")
    return Expression(text=text, tree=tree, variables=allowed, used=frozenset(_variables_in(tree)))


def to_casadi(tree: Node, symbols: Mapping[str, ca.SX]) -> ca.SX:
    """Build the CasADi expression of a parse tree, with ``symbols`` for its variables."""
    kind = tree[0]
    if kind == "num":
        return ca.SX(tree[1])
    if kind == "var":
        return symbols[tree[1]]
    if kind == "neg":
        return -to_casadi(tree[1], symbols)
    if kind == "bin":
        _, op, left, right = tree
        a, b = to_casadi(left, symbols), to_casadi(right, symbols)
        if op == "+":
            return a + b
        if op == "-":
            return a - b
        if op == "*":
            return a * b
        if op == "/":
            return a / b
        # Integer literal exponents become constpow (exact, defined for negative bases).
        return a**b
    _, name, args = tree
    return FUNCTIONS[name][1](*(to_casadi(arg, symbols) for arg in args))
