"""Check an `ODESpec`'s names and translate it to a jittable JAX vector field.

Parameters stay a dict of arrays passed at call time (so sweeping one never recompiles);
``number`` constants are folded in; derived parameters (``!d = 2*a``) are recomputed from the
parameters on every call, as XPPAUT recomputes them when a parameter changes.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import jax.scipy.special as jss

from .expr import Binary, Call, If, Name, Num, Unary, calls_in, names_in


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

#: XPPAUT functions that are refused, and why.
REFUSED_FUNCTIONS = {
    "delay": "delays (delay(x, tau)) are not supported: jaxphase needs an ODE",
    "ran": "random numbers (ran) are not supported: use jaxphase's stochastic models",
    "normal": "random numbers (normal) are not supported: use jaxphase's stochastic models",
    "besselj": "besselj is not supported",
    "bessely": "bessely is not supported",
    "besseli": "besseli is not supported",
    "besselk": "besselk is not supported",
    "hom_bcs": "hom_bcs (boundary conditions) is not supported",
    "sum": "sum(...)of(...) is not supported",
    "shift": "shift (array indexing) is not supported",
    "del_shft": "del_shft (delayed array indexing) is not supported",
    "ishift": "ishift (array indexing) is not supported",
    "lgamma": "lgamma is not supported",
    "gamma": "gamma is not supported",
    "poisson": "random numbers (poisson) are not supported",
}

_CMP = {
    "<": lambda a, b: _f(a < b),
    ">": lambda a, b: _f(a > b),
    "<=": lambda a, b: _f(a <= b),
    ">=": lambda a, b: _f(a >= b),
    "==": lambda a, b: _f(a == b),
    "!=": lambda a, b: _f(a != b),
    "&": lambda a, b: _f(_truth(a) & _truth(b)),
    "|": lambda a, b: _f(_truth(a) | _truth(b)),
}


def _power(a, b):
    # Integer exponents as repeated multiplication (exact, and defined for negative bases with
    # finite gradients at 0): what C's pow gives XPPAUT for x^2 with x < 0.
    if isinstance(b, float) and b.is_integer() and abs(b) <= 64:
        return a ** int(b)
    return jnp.power(a, b)


def _binary(op, a, b):
    if op == "+":
        return a + b
    if op == "-":
        return a - b
    if op == "*":
        return a * b
    if op == "/":
        return a / b
    if op == "^":
        return _power(a, b)
    return _CMP[op](a, b)


def evaluate(node, lookup, call):
    """Evaluate a tree: ``lookup(name)`` gives a name's value, ``call(name, args)`` a user
    function's. Python floats stay Python floats where possible (integer powers fold)."""
    if isinstance(node, Num):
        return node.value
    if isinstance(node, Name):
        return lookup(node.name)
    if isinstance(node, Unary):
        v = evaluate(node.operand, lookup, call)
        return -v if node.op == "-" else v
    if isinstance(node, Binary):
        return _binary(
            node.op, evaluate(node.left, lookup, call), evaluate(node.right, lookup, call)
        )
    if isinstance(node, If):
        c = evaluate(node.cond, lookup, call)
        return jnp.where(
            _truth(c), evaluate(node.then, lookup, call), evaluate(node.other, lookup, call)
        )
    if isinstance(node, Call):
        args = [evaluate(a, lookup, call) for a in node.args]
        if node.name in BUILTINS:
            return BUILTINS[node.name][1](*args)
        return call(node.name, args)
    raise TypeError(node)  # pragma: no cover


def evaluate_constant(node, known: dict, where) -> float:
    """A declaration's value from numbers already known (``par b=2*a`` after ``par a=1``)."""

    def lookup(name):
        if name not in known:
            raise where(f"unknown name {name!r} in a value")
        return known[name]

    def call(name, args):
        raise where(f"unknown function {name!r} in a value")

    for name in calls_in(node):
        if name not in BUILTINS:
            raise where(f"unknown function {name!r} in a value")
    return float(evaluate(node, lookup, call))


# -- checks -------------------------------------------------------------------------------------


def check(spec) -> None:
    """Every name and call resolves, no definition is circular, derived parameters depend on
    parameters alone: each failure names the file, line and name."""
    states = {n for n, _, _ in spec.states}
    globals_ = (
        states
        | set(spec.params)
        | set(spec.numbers)
        | set(spec.derived)
        | set(spec.fixed)
        | {"t", "pi"}
    )

    def check_tree(tree, line, allowed, what):
        for name in sorted(calls_in(tree)):
            if name in states:
                raise spec.error(
                    line,
                    f"delayed value {name}(...) is not supported: jaxphase needs an ODE",
                    "delay",
                )
            if name in REFUSED_FUNCTIONS:
                raise spec.error(line, REFUSED_FUNCTIONS[name], name)
            if name in BUILTINS:
                want = BUILTINS[name][0]
            elif name in spec.functions:
                want = len(spec.functions[name][0])
            else:
                raise spec.error(line, f"unknown function {name!r} in {what}")
            for node in _calls_named(tree, name):
                if len(node.args) != want:
                    raise spec.error(
                        line, f"{name} takes {want} argument(s), got {len(node.args)} in {what}"
                    )
        for name in sorted(names_in(tree)):
            if name not in allowed:
                if name in spec.functions or name in BUILTINS:
                    raise spec.error(line, f"function {name!r} used without arguments in {what}")
                raise spec.error(line, f"unknown name {name!r} in {what}")

    for name, tree, line in spec.states:
        check_tree(tree, line, globals_, f"{name}'")
    for name, (tree, line) in spec.fixed.items():
        check_tree(tree, line, globals_, name)
    for name, (tree, line) in spec.aux.items():
        check_tree(tree, line, globals_, f"aux {name}")
    for name, (args, tree, line) in spec.functions.items():
        check_tree(tree, line, globals_ | set(args), f"function {name}")
    param_like = set(spec.params) | set(spec.numbers) | set(spec.derived) | {"pi"}
    for name, (tree, line) in spec.derived.items():
        check_tree(tree, line, param_like, f"!{name} (derived parameters use parameters only)")
    for name, (_, line) in spec.init.items():
        if name not in states:
            raise spec.error(line, f"init of {name!r}, which is not a state variable")
    _check_cycles(spec)


def _calls_named(node, name):
    out = []

    def walk(n):
        if isinstance(n, Call):
            if n.name == name:
                out.append(n)
            for a in n.args:
                walk(a)
        elif isinstance(n, Unary):
            walk(n.operand)
        elif isinstance(n, Binary):
            walk(n.left)
            walk(n.right)
        elif isinstance(n, If):
            walk(n.cond)
            walk(n.then)
            walk(n.other)

    walk(node)
    return out


def _check_cycles(spec):
    graph, lines = {}, {}
    for name, (tree, line) in {**spec.fixed, **spec.derived}.items():
        graph[name] = (names_in(tree) | calls_in(tree)) & (
            set(spec.fixed) | set(spec.derived) | set(spec.functions)
        )
        lines[name] = line
    for name, (args, tree, line) in spec.functions.items():
        deps = names_in(tree) - set(args)
        graph[name] = (deps | calls_in(tree)) & (
            set(spec.fixed) | set(spec.derived) | set(spec.functions)
        )
        lines[name] = line
    state = {}

    def visit(n, path):
        if state.get(n) == "done":
            return
        if state.get(n) == "open":
            cyc = path[path.index(n) :] + [n]
            what = "recursive function" if n in spec.functions else "circular definition"
            raise spec.error(lines[n], f"{what} (not supported): " + " -> ".join(cyc))
        state[n] = "open"
        for m in sorted(graph.get(n, ())):
            visit(m, path + [n])
        state[n] = "done"

    for n in graph:
        visit(n, [])


# -- translation --------------------------------------------------------------------------------


class _Scope:
    """Values of names during one evaluation: fixed quantities and derived parameters are
    computed on first use and kept (so each is traced once per call)."""

    def __init__(self, spec, t, state_values, params):
        self.spec = spec
        self.values = {"t": t, "pi": math.pi, **spec.numbers, **params, **state_values}

    def lookup(self, name):
        if name in self.values:
            return self.values[name]
        if name in self.spec.derived:
            tree = self.spec.derived[name][0]
        else:
            tree = self.spec.fixed[name][0]
        v = evaluate(tree, self.lookup, self.call)
        self.values[name] = v
        return v

    def call(self, name, args):
        fargs, tree, _ = self.spec.functions[name]
        local = dict(zip(fargs, args))

        def lookup(n):
            return local[n] if n in local else self.lookup(n)

        return evaluate(tree, lookup, self.call)


def vector_field_fn(spec):
    """``fn(t, y, params) -> dy/dt`` (shape ``(n,)``) for the spec's states, in file order."""
    names = [n for n, _, _ in spec.states]
    trees = [tr for _, tr, _ in spec.states]

    def fn(t, y, params):
        scope = _Scope(spec, t, {n: y[i] for i, n in enumerate(names)}, params)
        out = [jnp.asarray(evaluate(tr, scope.lookup, scope.call), dtype=float) for tr in trees]
        return jnp.stack(jnp.broadcast_arrays(*out))

    return fn


def aux_fn(spec):
    """``aux(t, y, params) -> {name: value}`` for the spec's ``aux`` outputs."""
    names = [n for n, _, _ in spec.states]

    def fn(t, y, params):
        scope = _Scope(spec, t, {n: y[..., i] for i, n in enumerate(names)}, params)
        return {
            k: jnp.asarray(evaluate(tr, scope.lookup, scope.call), dtype=float)
            for k, (tr, _) in spec.aux.items()
        }

    return fn
