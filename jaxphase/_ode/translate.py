"""Check an `ODESpec`'s names and translate it to a jittable JAX vector field.

Parameters stay a dict of arrays passed at call time (so sweeping one never recompiles);
``number`` constants are folded in; derived parameters (``!d = 2*a``) are recomputed from the
parameters on every call, as XPPAUT recomputes them when a parameter changes.

Nothing here recurses in Python (a chain of 1500 user functions is a 1500-deep tree once
inlined): the evaluator and every check keep explicit stacks. What a file may cost is bounded
before anything is traced: `check` refuses a right-hand side that expands (user functions
inlined) to more than `MAX_OPERATIONS` operations, and a constant part of an expression that
is not finite (``1/0``, ``0^-1``, ``1e308^2``).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from .arrays import ArrayBlock
from .delays import check_delays
from .expr import (
    Binary,
    Call,
    If,
    Index,
    IPrime,
    JNum,
    Name,
    Node,
    Num,
    Shift,
    Sum,
    Unary,
    calls_in,
    children,
    names_in,
    postorder,
    to_text,
    walk,
)
from .names import BUILTINS, RESERVED, _f, _truth  # noqa: F401  (re-exported)
from .special import check_specials, special_call, time_use
from .tables import grid, lookup
from .volterra import T_PRIME, check_volterra

#: XPPAUT functions that are refused, and why.
REFUSED_FUNCTIONS = {
    "ran": "random numbers (ran) are not supported: use jaxphase's stochastic models",
    "normal": "random numbers (normal) are not supported: use jaxphase's stochastic models",
    "besselj": "besselj is not supported",
    "bessely": "bessely is not supported",
    "besseli": "besseli is not supported",
    "besselk": "besselk is not supported",
    "hom_bcs": "hom_bcs (boundary conditions) is not supported",
    "sum": "sum takes the form sum(i1,i2)of(expression)",
    "shift": "shift takes the form shift(variable, offset)",
    "del_shft": "del_shft (delayed array indexing) is not supported",
    "ishift": "ishift (array indexing) is not supported",
    "lgamma": "lgamma is not supported",
    "gamma": "gamma is not supported",
    "poisson": "random numbers (poisson) are not supported",
    "set": "set(x, k, value) (XPPAUT's write to the k-th variable after x, a side effect at an "
    "event) is not supported",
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

#: The most operations one evaluation of a file's right-hand side may expand to (user functions
#: inlined at every call, each fixed quantity counted once). Tracing costs ~0.13 ms and XLA's
#: compilation ~0.5 ms per operation (measured on 2 cores), and the integrators trace the field
#: several times (stages, Jacobians): 5 10^4 operations is minutes of compilation already,
#: while XPPAUT's largest example files have a few hundred.
MAX_OPERATIONS = 50_000

_ARITH = {
    "+": np.add,
    "-": np.subtract,
    "*": np.multiply,
    "/": np.divide,
}


def _is_float(x) -> bool:
    return type(x) is float or type(x) is np.float64


def _power(a, b):
    # Integer exponents as repeated multiplication (exact, and defined for negative bases with
    # finite gradients at 0): what C's pow gives XPPAUT for x^2 with x < 0.
    if _is_float(a) and _is_float(b):
        return _const_float(np.power, a, b)
    if _is_float(b) and float(b).is_integer() and abs(b) <= 64:
        return lax.integer_pow(a, int(b)) if _float_array(a) else a ** int(b)
    return jnp.power(a, b)


def _const_float(op, a, b) -> float:
    # Python's float arithmetic raises (1.0/0.0, 1e308**2) or goes complex ((-8.0)**0.5);
    # C's, which XPPAUT has, gives inf/nan. Numbers folded at trace time follow C.
    with np.errstate(all="ignore"):
        return float(op(np.float64(a), np.float64(b)))


_LAX = {"+": lax.add, "-": lax.sub, "*": lax.mul, "/": lax.div}


def _float_array(x) -> bool:
    return isinstance(x, jax.Array) and jnp.issubdtype(x.dtype, jnp.floating)


def _lax_ok(a, b) -> bool:
    # lax's primitives directly where no promotion or broadcasting is needed: jnp's operators
    # are jitted wrappers, ~5 times slower to trace (0.6 ms against 0.13 ms per operation),
    # which a file's 10^4-operation right-hand side feels at every trace.
    if _float_array(a):
        if _float_array(b):
            return a.shape == b.shape and a.dtype == b.dtype
        return type(b) is float
    return type(a) is float and _float_array(b)


def _binary(op, a, b):
    if op in _ARITH:
        if _is_float(a) and _is_float(b):
            return _const_float(_ARITH[op], a, b)
        if _lax_ok(a, b):
            return _LAX[op](a, b)
        if op == "+":
            return a + b
        if op == "-":
            return a - b
        if op == "*":
            return a * b
        return a / b
    if op == "^":
        return _power(a, b)
    return _CMP[op](a, b)


def _apply(node, vals):
    """A node's value from its operands' values (not for user-function calls)."""
    if isinstance(node, Unary):
        v = vals[0]
        if node.op == "+":
            return v
        return lax.neg(v) if _float_array(v) else -v
    if isinstance(node, Binary):
        return _binary(node.op, vals[0], vals[1])
    if isinstance(node, If):
        return jnp.where(_truth(vals[0]), vals[1], vals[2])
    return BUILTINS[node.name][1](*vals)


_EVAL, _APPLY, _STORE, _SUMEND = 0, 1, 2, 3


class _NotStatic(Exception):
    pass


def static_value(tree, spec, jks=None, ip=None):
    """The value of an index expression known at load time (numbers, ``number`` constants,
    ``pi``, built-ins, ``[j]`` over ``jks`` and ``i'`` over ``ip``), as a numpy array; raises
    `_NotStatic` for anything else (a parameter, a state, a user function)."""
    known = {"pi": math.pi, **spec.numbers}
    vals: dict = {}
    with np.errstate(all="ignore"):
        for node in postorder(tree):
            if isinstance(node, Num):
                v = np.float64(node.value)
            elif isinstance(node, Name):
                if node.name not in known:
                    raise _NotStatic(node.name)
                v = np.float64(known[node.name])
            elif isinstance(node, JNum):
                if jks is None:
                    raise _NotStatic("[j]")
                v = np.asarray(node.index(jks), dtype=float)
            elif isinstance(node, IPrime):
                if ip is None:
                    raise _NotStatic("i'")
                v = np.asarray(ip, dtype=float)
            elif isinstance(node, (Unary, Binary, If)) or (
                isinstance(node, Call) and node.name in BUILTINS
            ):
                v = np.asarray(_apply(node, [vals[id(c)] for c in children(node)]))
            else:
                raise _NotStatic(type(node).__name__)
            vals[id(node)] = v
    return vals[id(tree)]


def _static_int(tree, spec, jks=None, ip=None):
    # XPPAUT casts sum bounds and shift offsets to int (truncation: sum(-0.5,1.5) runs over
    # 0 and 1, shift(x,1.7) is shift(x,1); measured on XPPAUT 8).
    v = static_value(tree, spec, jks, ip)
    if not np.all(np.isfinite(v)):
        raise _NotStatic("not finite")
    return np.trunc(v).astype(np.int64)


def evaluate(root, scope, env=None, jks=None):
    """The value of a tree, without recursion: names resolve in ``env`` (a user function's
    arguments), then in ``scope`` (`_Scope`: states, parameters, fixed quantities computed on
    first use); user functions are inlined at each call. ``jks``: the values of ``j`` when
    ``root`` is an array template (its `Index`/`JNum` nodes are then vectors over ``j``)."""
    # "#j" in env marks the template's own expressions (and the functions it calls), where
    # values carry the j axis; fixed quantities met on the way are evaluated without it.
    if jks is not None:
        env = {**(env or {}), "#j": True}
    todo = [(_EVAL, root, env)]
    vals: list = []
    functions = scope.spec.functions
    while todo:
        what, node, env = todo.pop()
        if what == _EVAL:
            if isinstance(node, Num):
                vals.append(node.value)
            elif isinstance(node, Name):
                name = node.name
                if env is not None and name in env:
                    vals.append(env[name])
                elif name in scope.values:
                    vals.append(scope.values[name])
                else:
                    v = scope.resolve(name)
                    if v is not None:
                        scope.values[name] = v
                        vals.append(v)
                    else:  # a fixed quantity or derived parameter: computed once, then kept
                        todo.append((_STORE, name, None))
                        todo.append((_EVAL, scope.tree(name), None))
            elif isinstance(node, IPrime):
                vals.append(jnp.asarray(env["i'"], dtype=float))
            elif isinstance(node, JNum):
                vals.append(jnp.asarray(node.index(jks), dtype=float))
            elif isinstance(node, Index):
                vals.append(scope.gather(np.array([f"{node.base}{i}" for i in node.index(jks)])))
            elif isinstance(node, Shift):
                ip = None if env is None else env.get("i'")
                pos = scope.spec.table_pos[node.base] + _static_int(
                    node.offset, scope.spec, jks, ip
                )
                pos = np.clip(pos, 0, len(scope.spec.table) - 1)  # masked-out sum terms
                vals.append(scope.gather(np.asarray(scope.spec.table, dtype=object)[pos]))
            elif isinstance(node, Sum):
                lo = _static_int(node.lo, scope.spec, jks)
                hi = _static_int(node.hi, scope.spec, jks)
                a, b = int(np.min(lo)), int(np.max(hi))
                if b < a:
                    vals.append(0.0)
                    continue
                nb = 1 if (env is not None and env.get("#j")) else scope.nbatch
                ip = np.arange(a, b + 1).reshape((b - a + 1,) + (1,) * nb)
                mask = None if (np.ndim(lo) == 0 and np.ndim(hi) == 0) else (ip >= lo) & (ip <= hi)
                todo.append((_SUMEND, (ip, mask), env))
                todo.append((_EVAL, node.body, {**(env or {}), "i'": ip}))
            elif isinstance(node, Call) and node.name == "delay":
                vals.append(scope.delayed(node, jks))
            elif isinstance(node, (Unary, Binary, If, Call)):
                todo.append((_APPLY, node, env))
                kids = (
                    node.args
                    if isinstance(node, Call)
                    else (node.operand,)
                    if isinstance(node, Unary)
                    else (node.left, node.right)
                    if isinstance(node, Binary)
                    else (node.cond, node.then, node.other)
                )
                for kid in reversed(kids):
                    todo.append((_EVAL, kid, env))
            else:  # pragma: no cover
                raise TypeError(node)
        elif what == _APPLY:
            k = len(node.args) if isinstance(node, Call) else _ARITY[type(node)]
            args = vals[len(vals) - k :]
            del vals[len(vals) - k :]
            if isinstance(node, Call) and node.name in scope.spec.tables:
                vals.append(scope.table_lookup(node.name, args[0]))
            elif isinstance(node, Call) and node.name in scope.spec.specials:
                vals.append(special_call(scope, node.name, args[0]))
            elif isinstance(node, Call) and node.name not in BUILTINS:
                fargs, tree, _ = functions[node.name]
                fenv = dict(zip(fargs, args))
                if env is not None and env.get("#j"):
                    fenv["#j"] = True
                todo.append((_EVAL, tree, fenv))
            else:
                vals.append(_apply(node, args))
        elif what == _SUMEND:
            ip, mask = node
            v = jnp.asarray(vals.pop(), dtype=float)
            shape = jnp.broadcast_shapes(v.shape, ip.shape, () if mask is None else mask.shape)
            v = jnp.broadcast_to(v, shape)
            if mask is not None:
                v = jnp.where(mask, v, 0.0)
            vals.append(jnp.sum(v, axis=0))
        else:  # _STORE
            scope.values[node] = vals[-1]
    assert len(vals) == 1
    return vals[0]


_ARITY = {Unary: 1, Binary: 2, If: 3}


# -- checks -------------------------------------------------------------------------------------


def check(spec) -> None:
    """Every name and call resolves, no definition is circular, derived parameters depend on
    parameters alone, constants are finite and the expanded size is bounded: each failure
    names the file, line and construct."""
    states = {n for n, _, _ in spec.states}
    spec.state_index = {n: i for i, (n, _, _) in enumerate(spec.states)}
    # XPPAUT's variable table, which shift(x, k) walks: the states, then the fixed quantities,
    # each in file order.
    spec.table = [n for n, _, _ in spec.states] + list(spec.fixed)
    spec.table_pos = {n: i for i, n in enumerate(spec.table)}
    spec.block_of = {}
    globals_ = (
        states
        | set(spec.params)
        | set(spec.numbers)
        | set(spec.derived)
        | set(spec.fixed)
        | set(spec.algebraic)  # DAEs (dae.py): solved inside the right-hand side
        | {w for w, _ in spec.wieners}  # (noise_model.py: set to 0 in the drift)
        | {"t", "pi"}
        | {k.name for k in spec.kernels}  # int{...} placeholders (volterra.py)
    )
    check_volterra(spec)

    def check_tree(tree, line, allowed, what):
        calls = {}
        for node in walk(tree):
            if isinstance(node, Call):
                calls.setdefault(node.name, []).append(node)
        for name in sorted(calls):
            if name in states:
                raise spec.error(
                    line,
                    f"delayed value {name}(...) is not supported (write delay({name}, tau): "
                    "docs/delays.md)",
                    "delay",
                )
            if name in REFUSED_FUNCTIONS:
                raise spec.error(line, REFUSED_FUNCTIONS[name], name)
            if name in BUILTINS:
                want = BUILTINS[name][0]
            elif name == "delay":  # delay(x, tau): a delay model (delays.py)
                want = 2
            elif name in spec.tables or name in spec.specials:
                want = 1
            elif name in spec.functions:
                want = len(spec.functions[name][0])
            else:
                raise spec.error(line, f"unknown function {name!r} in {what}", "unknown name")
            for node in calls[name]:
                if len(node.args) != want:
                    raise spec.error(
                        line, f"{name} takes {want} argument(s), got {len(node.args)} in {what}"
                    )
        for name in sorted(names_in(tree)):
            if name not in allowed:
                if (
                    name in spec.functions
                    or name in BUILTINS
                    or name in {**spec.tables, **spec.specials}
                ):
                    raise spec.error(line, f"function {name!r} used without arguments in {what}")
                raise spec.error(line, f"unknown name {name!r} in {what}", "unknown name")

    trees = []  # (tree, line, allowed names, what, local argument names)
    for name, tree, line in spec.states:
        trees.append((tree, line, globals_, f"{name}'", ()))
    for name, (tree, line) in spec.fixed.items():
        trees.append((tree, line, globals_, name, ()))
    for name, (tree, line) in spec.aux.items():
        trees.append((tree, line, globals_, f"aux {name}", ()))
    for g in spec.globals:
        trees.append((g.condition, g.line, globals_, "the global's condition", ()))
        for name, tree in g.assignments:
            trees.append((tree, g.line, globals_, f"the global's {name}=", ()))
    for name, (args, tree, line) in spec.functions.items():
        trees.append((tree, line, globals_ | set(args), f"function {name}", args))
    param_like = set(spec.params) | set(spec.numbers) | set(spec.derived) | {"pi"}
    for name, tab in spec.tables.items():
        if tab.formula is not None:
            trees.append(
                (tab.formula, tab.line, param_like | {"t"}, f"table {name} (t and parameters)", ())
            )
    for name, (tree, line) in spec.derived.items():
        trees.append(
            (tree, line, param_like, f"!{name} (derived parameters use parameters only)", ())
        )
    for tree, line in spec.constraints:
        trees.append((tree, line, globals_, "the algebraic constraint 0 = ...", ()))
    for k in spec.kernels:  # volterra.py: K of the lag t, the integrand of t, t' and the state
        what = f"the integral {k.text[:40]}"
        if k.factor is not None:
            trees.append((k.factor, k.line, globals_, what, ()))
        trees.append((k.body, k.line, globals_ | {T_PRIME}, what, ()))
    for name, (tree, line) in spec.algebraic.items():
        trees.append((tree, line, param_like, f"the guess of solv {name} (parameters only)", ()))
    for tree, line, allowed, what, _ in trees:
        check_tree(tree, line, allowed, what)
        _check_arrays(spec, tree, line, what)
    check_specials(spec, (static_value, _NotStatic))
    # Delays and histories (x(0) = f(t)): after the trees, so that a file's other constructs
    # are named first.
    check_delays(spec)
    if spec.late_errors:
        raise spec.late_errors[0]
    for name, (_, line) in spec.init.items():
        if name not in states:
            raise spec.error(line, f"init of {name!r}, which is not a state variable")
    _check_cycles(spec)
    _vectorize_blocks(spec)
    _check_size(spec)
    for tree, line, _, what, args in trees:
        _check_constants(spec, tree, line, what, set(args))


def _check_arrays(spec, tree, line, what):
    """``sum`` bounds and ``shift`` offsets must be known at load time (numbers, ``number``
    constants, ``i'``), and every variable a ``shift`` reaches must exist; fills in each
    `Shift`'s ``targets``."""
    stack = [(tree, None)]
    while stack:
        node, ip = stack.pop()
        if isinstance(node, Sum):
            try:
                lo = int(_static_int(node.lo, spec))
                hi = int(_static_int(node.hi, spec))
            except _NotStatic:
                raise spec.error(
                    line,
                    f"in {what}: the bounds of {to_text(node, 40)} must be numbers or 'number' "
                    "constants (a parameter would change the number of terms)",
                    "sum",
                ) from None
            stack.append((node.body, np.arange(lo, hi + 1) if hi >= lo else np.arange(0)))
            continue
        if isinstance(node, Shift):
            if node.base not in spec.table_pos:
                raise spec.error(
                    line,
                    f"in {what}: shift({node.base}, ...) needs a state variable or fixed "
                    f"quantity, {node.base!r} is not one",
                    "shift",
                )
            try:
                k = _static_int(node.offset, spec, ip=ip)
            except _NotStatic:
                raise spec.error(
                    line,
                    f"in {what}: the offset of {to_text(node, 40)} must be a number or an "
                    "expression of i'",
                    "shift",
                ) from None
            pos = spec.table_pos[node.base] + np.atleast_1d(k)
            bad = pos[(pos < 0) | (pos >= len(spec.table))]
            if bad.size:
                raise spec.error(
                    line,
                    f"in {what}: {to_text(node, 40)} reaches position {int(bad[0])} of XPPAUT's "
                    f"variable table (the states, then the fixed quantities: 0..."
                    f"{len(spec.table) - 1})",
                    "shift",
                )
            node.targets = frozenset(spec.table[int(p)] for p in np.unique(pos))
        stack.extend((c, ip) for c in children(node))


def deps_in(tree) -> set:
    """The names a tree reads: its bare names and the variables its shifts reach."""
    out = names_in(tree)
    for node in walk(tree):
        if isinstance(node, Shift):
            out |= node.targets
    return out


def _vectorize_blocks(spec):
    """Which fixed arrays are evaluated as one vector: those whose elements do not depend on
    one another (``an[j] = ... + an[j-1]`` is a recurrence, evaluated element by element)."""
    fixed_blocks = [b for b in spec.blocks if b.kind == "fixed"]
    if len(fixed_blocks) > 100:  # nested gathers recurse once per array: keep that bounded
        for b in fixed_blocks:
            b.vectorized = False
        return
    graph = _graph(spec)
    for b in fixed_blocks:
        own = set(b.names)
        seen, todo = set(), [d for n in b.names for d in graph.get(n, ())]
        hit = False
        while todo:
            n = todo.pop()
            if n in own:
                hit = True
                break
            if n in seen:
                continue
            seen.add(n)
            todo.extend(graph.get(n, ()))
        b.vectorized = not hit
        if b.vectorized:
            for pos, n in enumerate(b.names):
                spec.block_of[n] = (b, pos)


def _check_constants(spec, tree, line, what, local):
    """The parts of an expression made of numbers alone (literals, ``number`` constants, pi,
    built-ins of them) must be finite: ``1/0`` or ``1e308^2`` is a typo or a division by zero
    that XPPAUT would silently replace by a large finite number. (With parameters or states
    involved, IEEE arithmetic applies at run time and the solver's status reports the
    consequence.)"""
    known = {"pi": math.pi, **spec.numbers}
    value = {}
    with np.errstate(all="ignore"):
        for node in postorder(tree):
            if isinstance(node, Num):
                v = node.value
            elif isinstance(node, Name):
                v = known.get(node.name) if node.name not in local else None
            elif isinstance(node, Call) and node.name not in BUILTINS:
                v = None
            elif isinstance(node, (Sum, Shift, IPrime, JNum, Index)):
                v = None
            else:
                ops = [value[id(c)] for c in children(node)]
                if any(o is None for o in ops):
                    v = None
                else:
                    v = float(np.asarray(_apply(node, [np.float64(o) for o in ops])))
            value[id(node)] = v
            if v is not None and not math.isfinite(v):
                raise spec.error(
                    line,
                    f"in {what}: the constant {to_text(node, 40)} evaluates to {v} (a constant "
                    "that is not finite is refused: XPPAUT would go on with it, or with a large "
                    "number in place of a division by zero)",
                    "constant",
                )


def _topological(spec):
    """Fixed quantities, derived parameters and functions, each after what it uses (the
    definition graph is acyclic: `_check_cycles` ran)."""
    graph = _graph(spec)
    order, state = [], {}
    for root in graph:
        if root in state:
            continue
        stack = [(root, iter(sorted(graph[root])))]
        state[root] = "open"
        while stack:
            n, it = stack[-1]
            m = next(it, None)
            if m is None:
                stack.pop()
                state[n] = "done"
                order.append(n)
            elif m not in state:
                state[m] = "open"
                stack.append((m, iter(sorted(graph.get(m, ())))))
    return order


def _cost(spec) -> dict:
    """Operations of each definition with the functions it calls inlined (a function's cost is
    paid at every call; a fixed quantity's once per evaluation)."""
    cost: dict = {}
    for name in _topological(spec):
        if name in spec.tables:
            cost[name] = 10.0  # a lookup; the formula is evaluated once per call, vectorized
            continue
        if name in spec.functions:
            tree = spec.functions[name][1]
        elif name in spec.fixed:
            tree = spec.fixed[name][0]
        else:
            tree = spec.derived[name][0]
        cost[name] = _tree_cost(tree, spec, cost)
    return cost


def _tree_cost(tree, spec, cost) -> float:
    c = 0.0
    for node in walk(tree):
        c += 1
        if isinstance(node, Call) and node.name in spec.functions:
            c += cost[node.name]
    return c


def _check_size(spec):
    # An array equation or vectorized fixed array is traced once, as its template.
    cost = _cost(spec)
    in_block = set(spec.block_of)
    for b in spec.blocks:
        if b.kind == "ode":
            in_block.update(b.names)
    total = sum(cost[n] for n in (set(spec.fixed) | set(spec.derived)) - in_block)
    total += sum(
        _tree_cost(b.tree, spec, cost)
        for b in spec.blocks
        if b.kind == "ode" or (b.vectorized and b.names[0] in spec.block_of)
    )
    worst = None
    for name, tree, line in spec.states:
        c = _tree_cost(tree, spec, cost)
        if name not in in_block:
            total += c
        if worst is None or c > worst[0]:
            worst = (c, f"{name}'", line)
    for name, (_, line) in {**spec.fixed, **spec.derived}.items():
        if cost[name] > worst[0]:
            worst = (cost[name], name, line)
    for k in spec.kernels:  # volterra.py: each integrand and kernel K, traced once
        for tree in (k.body, k.factor):
            c = 0.0 if tree is None else _tree_cost(tree, spec, cost)
            total += c
            if c > worst[0]:
                worst = (c, f"the integral {k.text[:40]}", k.line)
    if total > MAX_OPERATIONS:
        raise spec.error(
            worst[2],
            f"the right-hand side expands to {total:.3g} operations with its functions inlined "
            f"(limit {MAX_OPERATIONS}; the largest part is {worst[1]}, {worst[0]:.3g})",
            "size",
        )


def explicit_time(spec) -> bool:
    """Whether the right-hand side uses ``t`` (directly, or through fixed quantities and user
    functions; a function argument named ``t`` shadows it). Syntactic: ``0*t`` counts."""
    uses = time_uses(spec)
    return any(_tree_uses_t(tree, set(), uses) for _, tree, _ in spec.states)


def time_uses(spec) -> dict:
    """For each definition (fixed quantity, derived parameter, function, table), whether it
    reads ``t`` (a table formula's ``t`` is its own variable)."""
    uses: dict = {}
    for name in _topological(spec):
        if name in spec.tables:
            tab = spec.tables[name]
            uses[name] = tab.formula is not None and _tree_uses_t(tab.formula, {"t"}, uses)
            continue
        if name in spec.functions:
            args, tree, _ = spec.functions[name]
        else:
            args, tree = (), (spec.fixed.get(name) or spec.derived[name])[0]
        uses[name] = _tree_uses_t(tree, set(args), uses)
    for name, sp in spec.specials.items():  # after the fixed quantities, as XPPAUT
        uses[name] = time_use(spec, sp, uses)
    return uses


def _tree_uses_t(tree, local, uses) -> bool:
    for node in walk(tree):
        if isinstance(node, Name):
            if node.name == "t" and "t" not in local:
                return True
            if node.name not in local and uses.get(node.name):
                return True
        elif isinstance(node, Call) and uses.get(node.name):
            return True
        elif isinstance(node, Shift) and any(uses.get(n) for n in node.targets):
            return True
    return False


def _graph(spec) -> dict:
    defs = set(spec.fixed) | set(spec.derived) | set(spec.functions) | set(spec.tables)
    graph = {}
    for name, tab in spec.tables.items():
        tree = tab.formula
        graph[name] = set() if tree is None else ((deps_in(tree) - {"t"}) | calls_in(tree)) & defs
    for name, (tree, _) in {**spec.fixed, **spec.derived}.items():
        graph[name] = (deps_in(tree) | calls_in(tree)) & defs
    for name, (args, tree, _) in spec.functions.items():
        graph[name] = ((deps_in(tree) - set(args)) | calls_in(tree)) & defs
    return graph


def _called_outside(spec, names) -> bool:
    """Whether anything in the file but the functions ``names`` themselves calls one of them:
    every expression tree anywhere in ``spec`` (equations, fixed quantities, aux, tables,
    globals, specials, constraints, array templates) is searched, and a special's function
    argument counts as a call."""
    seen = set()
    stack = [v for k, v in vars(spec).items() if k != "functions"]
    stack += [v for k, v in spec.functions.items() if k not in names]
    while stack:
        v = stack.pop()
        if isinstance(v, Node):
            if any(isinstance(n, Call) and n.name in names for n in walk(v)):
                return True
        elif isinstance(v, str):
            if v in names:
                return True
        elif isinstance(v, dict):
            stack.extend(v.values())
        elif isinstance(v, (list, tuple, set, frozenset)):
            stack.extend(v)
        elif hasattr(v, "__dict__") or hasattr(v, "__slots__"):
            if id(v) in seen:
                continue
            seen.add(id(v))
            if hasattr(v, "__dict__"):
                stack.extend(vars(v).values())
            for slot in getattr(type(v), "__slots__", ()):
                stack.append(getattr(v, slot, None))
    return False


def _check_cycles(spec):
    graph = _graph(spec)
    lines = {n: v[-1] for n, v in {**spec.fixed, **spec.derived, **spec.functions}.items()}
    lines.update({n: tab.line for n, tab in spec.tables.items()})
    state: dict = {}
    for root in graph:
        if root in state:
            continue
        path = [root]
        stack = [iter(sorted(graph[root]))]
        state[root] = "open"
        while stack:
            m = next(stack[-1], None)
            if m is None:
                stack.pop()
                state[path.pop()] = "done"
            elif state.get(m) == "open":
                cyc = path[path.index(m) :] + [m]
                what = "recursive function" if m in spec.functions else "circular definition"
                if what == "recursive function" and not _called_outside(spec, set(cyc)):
                    # Recursive functions that nothing calls: ignored, as XPPAUT loads them
                    # (test.ode defines fact(x) and never uses it).
                    for name in set(cyc):
                        spec.functions.pop(name, None)
                    spec.notes.append(
                        f"line {lines[m]}: recursive function {' -> '.join(cyc)} is never "
                        "called: ignored"
                    )
                    return _check_cycles(spec)
                raise spec.error(lines[m], f"{what} (not supported): " + " -> ".join(cyc), what)
            elif m not in state:
                state[m] = "open"
                path.append(m)
                stack.append(iter(sorted(graph.get(m, ()))))


# -- translation --------------------------------------------------------------------------------


class _Scope:
    """Values of names during one evaluation: fixed quantities and derived parameters are
    computed on first use and kept (so each is traced once per call).

    With ``y`` (the 1-D state vector) the evaluation is vectorized: states are read from ``y``
    on first use, array templates gather their indexed names from ``y`` and from the vectors
    of fixed arrays (each computed once, `block_value`). Without it (aux outputs with batch
    axes, events) every name is a scalar from ``state_values`` and arrays are per element."""

    def __init__(self, spec, t, state_values, params, y=None, lagged=None, kernels=None):
        self.spec = spec
        self.params, self.lagged = params, lagged
        self.values = {"t": t, "pi": math.pi, **spec.numbers, **params, **state_values}
        if kernels is not None:  # the integrals' values at t (volterra.py's placeholders)
            self.values.update({k.name: kernels[i] for i, k in enumerate(spec.kernels)})
        self.y = y
        first = next(iter(state_values.values()), 0.0)
        self.nbatch = 0 if y is not None else jnp.ndim(first)
        self.blocks: dict = {}
        self._open: set = set()

    def evaluate(self, tree, env=None):
        # For special.py's functions of two arguments, which cannot import this module (it
        # imports them).
        return evaluate(tree, self, env=env)

    def tree(self, name):
        if name in self.spec.derived:
            return self.spec.derived[name][0]
        return self.spec.fixed[name][0]

    def resolve(self, name):
        """A state (vectorized mode) or an element of a vectorized fixed array; else None."""
        if self.y is None:
            return None
        i = self.spec.state_index.get(name)
        if i is not None:
            return self.y[i]
        hit = self.spec.block_of.get(name)
        if hit is not None:
            block, pos = hit
            return self.block_value(block)[pos]
        return None

    def value(self, name):
        return evaluate(Name(name), self)

    def delayed(self, node, jks):
        """``delay(x, tau)``: ``x`` (a state, or ``v[j]``) evaluated on the state at ``t - tau``
        (``lagged[i]``, ``i`` the delay's slot, delays.py)."""
        if self.lagged is None:
            raise ValueError(
                f"{self.spec.file}: delay(...) needs the history (evaluate a delay model's field "
                "through its delay_field)"
            )
        from .delays import key

        i = list(self.spec.delays).index(key(node.args[1]))
        sub = _Scope(self.spec, self.values["t"], {}, self.params, y=self.lagged[i])
        return evaluate(node.args[0], sub, jks=jks)

    def table_lookup(self, name, x):
        """``name(x)`` for a table (its values computed once per evaluation)."""
        return lookup(self.spec.tables[name], self.table_values(name), x)

    def table_values(self, name):
        """A table's values at its nodes (computed once per evaluation)."""
        tab = self.spec.tables[name]
        key = ("table", name)
        if key not in self.blocks:
            if tab.formula is None:
                y = jnp.asarray(tab.values)
            else:
                v = evaluate(tab.formula, self, env={"t": jnp.asarray(grid(tab))})
                y = jnp.broadcast_to(jnp.asarray(v, dtype=float), (tab.n,))
            self.blocks[key] = y
        return self.blocks[key]

    def block_value(self, block):
        """A vectorized fixed array's values over its ``j`` (computed once per evaluation)."""
        key = id(block)
        if key not in self.blocks:
            if key in self._open:  # pragma: no cover (check() keeps recurrences per element)
                raise RuntimeError(f"array {block.base} depends on itself")
            self._open.add(key)
            v = evaluate(block.tree, self, jks=np.asarray(block.ks))
            self.blocks[key] = jnp.broadcast_to(jnp.asarray(v, dtype=float), (len(block.ks),))
            self._open.discard(key)
        return self.blocks[key]

    def gather(self, names):
        """The values of an array of names (numpy, object or str), same shape (+ batch axes
        in scalar mode): one gather from the state vector where all are states, else from a
        pool of the states, the fixed arrays involved and the scalars."""
        flat = [str(n) for n in np.ravel(names)]
        shape = np.shape(names)
        if self.y is None:
            # names over i' come shaped (L, 1, ...) against the batch axes: drop those ones
            if len(shape) > self.nbatch:
                shape = shape[: len(shape) - self.nbatch]
            vals = [self.value(n) for n in flat]
            stacked = jnp.stack(jnp.broadcast_arrays(*vals))
            return stacked.reshape(shape + stacked.shape[1:])
        si = self.spec.state_index
        if all(n in si for n in flat):
            idx = np.array([si[n] for n in flat], dtype=np.int64)
            return _take(self.y, idx).reshape(shape)
        # Two common cases without the pool (whose concatenate and gather were most of the
        # operations of a field built of small arrays: XPPAUT's itoy.ode, 4 states, 1054
        # operations, 90 s of XLA compilation in the shooting): all names elements of one
        # vectorized fixed array (``x2n[j]``), or none a state or an array element (``q[j]``
        # over ``num q1=0, q2=...``: numbers are a constant).
        hits = [self.spec.block_of.get(n) for n in flat]
        if hits and all(h is not None for h in hits) and len({id(h[0]) for h in hits}) == 1:
            pos = np.array([h[1] for h in hits], dtype=np.int64)
            return _take(self.block_value(hits[0][0]), pos).reshape(shape)
        if all(h is None for h in hits) and not any(n in si for n in flat):
            vals = [self.value(n) for n in flat]
            if all(_is_float(v) or type(v) is int for v in vals):
                return np.asarray(vals, dtype=float).reshape(shape)
            vals = [jnp.asarray(v, dtype=float) for v in vals]
            return jnp.stack(jnp.broadcast_arrays(*vals)).reshape(shape)
        pieces, offset, at, boff, scalars = [self.y], int(self.y.shape[0]), {}, {}, []
        for n in dict.fromkeys(flat):
            if n in si:
                at[n] = si[n]
                continue
            hit = self.spec.block_of.get(n)
            if hit is not None:
                block, pos = hit
                if id(block) not in boff:
                    boff[id(block)] = offset
                    pieces.append(self.block_value(block))
                    offset += len(block.ks)
                at[n] = boff[id(block)] + pos
            else:
                scalars.append(n)
        if scalars:
            vals = [jnp.asarray(self.value(n), dtype=float) for n in scalars]
            pieces.append(jnp.stack(jnp.broadcast_arrays(*vals)))
            for k, n in enumerate(scalars):
                at[n] = offset + k
        pool = jnp.concatenate([jnp.asarray(p, dtype=float) for p in pieces])
        return _take(pool, np.array([at[n] for n in flat], dtype=np.int64)).reshape(shape)


def _take(v, idx):
    """``v[idx]`` for a numpy index array: a static slice where ``idx`` is a contiguous
    increasing range (or a single index), else one gather with the indices known in range
    (no wrap-around arithmetic on them)."""
    idx = np.asarray(idx, dtype=np.int64)
    if idx.size >= 1 and (idx.size == 1 or np.all(np.diff(idx) == 1)):
        return v[int(idx[0]) : int(idx[0]) + idx.size]
    return v.at[idx].get(
        mode="promise_in_bounds", indices_are_sorted=bool(np.all(np.diff(idx) >= 0))
    )


def vector_field_fn(spec):
    """``fn(t, y, params) -> dy/dt`` (shape ``(n,)``) for the spec's states, in file order.

    An array equation ``x[a..b]' = ...`` is evaluated once over all its elements (its
    template, `arrays.ArrayBlock`), the other equations one by one."""
    names = [n for n, _, _ in spec.states]
    trees = [tr for _, tr, _ in spec.states]
    starts = {b.names[0]: b for b in spec.blocks if b.kind == "ode"}
    plan, i = [], 0
    while i < len(names):
        b = starts.get(names[i])
        if b is not None and tuple(names[i : i + len(b.names)]) == b.names:
            plan.append(b)
            i += len(b.names)
        else:
            plan.append(trees[i])
            i += 1

    def fn(t, y, params, lagged=None, kernels=None):
        # lagged: (d, n), the state at t - tau_i for a delay model (delays.py); kernels: (m,),
        # the integrals at t of a Volterra model (volterra.py)
        if jnp.ndim(y) != 1:
            scope = _Scope(spec, t, {n: y[i] for i, n in enumerate(names)}, params, kernels=kernels)
            out = [jnp.asarray(evaluate(tr, scope), dtype=float) for tr in trees]
            return jnp.stack(jnp.broadcast_arrays(*out))
        scope = _Scope(spec, t, {}, params, y=y, lagged=lagged, kernels=kernels)
        out = []
        for item in plan:
            if isinstance(item, ArrayBlock):
                v = evaluate(item.tree, scope, jks=np.asarray(item.ks))
                out.append(jnp.broadcast_to(jnp.asarray(v, dtype=float), (len(item.ks),)))
            else:
                out.append(jnp.reshape(jnp.asarray(evaluate(item, scope), dtype=float), (1,)))
        return jnp.concatenate(out)

    return fn


def aux_fn(spec):
    """``aux(t, y, params) -> {name: value}`` for the spec's ``aux`` outputs."""
    names = [n for n, _, _ in spec.states]

    def fn(t, y, params):
        scope = _Scope(spec, t, {n: y[..., i] for i, n in enumerate(names)}, params)
        return {k: jnp.asarray(evaluate(tr, scope), dtype=float) for k, (tr, _) in spec.aux.items()}

    return fn
