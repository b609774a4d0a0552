"""Semi-explicit index-1 DAEs in .ode files: ``0 = g(...)`` constraints and ``solv z = guess``.

XPPAUT writes a differential-algebraic system as ordinary equations ``x' = f(x, z)`` whose
right-hand sides read algebraic variables ``z``, declared by ``solv z=guess`` (also ``solve``;
a bare ``solv z`` guesses 0), and as many constraints ``0 = g(x, z)``. Its engine solves
``g(x, z) = 0`` for ``z`` by Newton's method inside every evaluation of the right-hand side
(dae_fun.c: fixed quantities, then the algebraic solve, then the ``x'`` equations).

Here the same system is a model whose state is the differential variables alone: the
right-hand side solves the constraints for ``z`` by Newton's method (from the file's guess, at
most `MAX_NEWTON_STEPS` steps with the exact Jacobian, converged when the correction is below
``NEWTON_RTOL max|z| + NEWTON_ATOL``), then evaluates the ``x'`` equations with that ``z``. The
derivative of the root is the implicit-function one (a ``custom_jvp``), so the field is differentiable (forward and reverse), jittable and vmappable, and every verb of an
ODE model applies unchanged. Where the solve fails (no convergence, a singular Jacobian, a
non-finite value) the algebraic values and so the right-hand side are NaN: an integration
through such a state ends with a failure status, never with a silently wrong number. The
algebraic variables are also ``aux`` outputs of the model (``model.aux(t, y)["z"]``).

Two differences from XPPAUT, both documented in docs/coming-from-xppaut.md:

- XPPAUT stops its Newton iteration when ``sum |g| < NEWT_TOL`` (default 1e-3, with a
  finite-difference Jacobian, JAC_EPS); here the root is converged to rounding. XPPAUT's
  right-hand side is therefore up to 1e-4 (relative, measured on its example files) away from
  the exact one at its default tolerance; with ``NEWT_TOL=1e-13`` they agree to 1e-12
  (benchmarks/ode_census.py).
- XPPAUT starts each solve from the previous solution (it keeps state between calls); a
  right-hand side that is a function of the state can only start from the file's guess. On a
  constraint with several roots (``0 = v(1 - v^2) - w``, dae_ex3.ode) XPPAUT may follow a
  branch, or jump to another at a fold, where jaxphase takes the root Newton reaches from
  the guess.

Refused, with one line naming the file and line: a different number of constraints and
``solv`` variables (XPPAUT's own rule), a constraint that does not involve any ``solv``
variable (it constrains the differential variables: index 2 or higher), constraints that are
structurally singular in the ``solv`` variables (no assignment of one variable to each
constraint), ``solv`` guesses that are not expressions of parameters, and ``global`` events
whose condition or resets read an algebraic variable.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .expr import calls_in, names_in, parse_expression
from .translate import (
    MAX_OPERATIONS,
    _cost,
    _Scope,
    _tree_cost,
    _tree_uses_t,
    aux_fn,
    evaluate,
    time_uses,
)
from .translate import vector_field_fn as _ode_field

#: The most Newton steps of one algebraic solve. Newton converges quadratically from a good
#: guess (2-6 steps on XPPAUT's examples; 1-2 on the linear ones, pend-cart1.ode); 50 leaves
#: room for a guess far from the root, and a solve that needs more fails (NaN).
MAX_NEWTON_STEPS = 50
#: Convergence of the algebraic solve: the Newton correction below ``NEWTON_RTOL |z| +
#: NEWTON_ATOL`` (in the units of each algebraic variable; the absolute part is for a root at
#: 0). Tight enough that the right-hand side is the exact one to rounding (1e-12 relative).
NEWTON_RTOL = 1e-12
NEWTON_ATOL = 1e-14


# -- parsing (called by parser.py) --------------------------------------------------------------


def parse_constraint(spec, line, s, where) -> None:
    """``0 = expression``: an algebraic constraint."""
    text = s.split("=", 1)[1]
    spec.constraints.append((parse_expression(text, where), line))


def parse_solv(spec, line, rest, where) -> None:
    """``solv z=guess`` (several per line allowed; a bare name guesses 0, as XPPAUT)."""
    from .names import _declare, assignments

    pairs = assignments(rest, where)
    if not pairs:
        raise where("syntax error: expected 'solv name=guess'", "dae")
    for name, text in pairs:
        _declare(spec, line, name, "algebraic variable")
        spec.algebraic[name] = (parse_expression(text, where), line)


# -- checks -------------------------------------------------------------------------------------


def _reach(spec, tree, local=frozenset()) -> set:
    """The names a tree reads, through the fixed quantities and functions it uses (without
    recursion: a chain of definitions is walked with a stack)."""
    out, seen = set(), set()
    todo = [(tree, frozenset(local))]
    while todo:
        node, loc = todo.pop()
        for name in names_in(node) - loc:
            out.add(name)
            if name in spec.fixed and name not in seen:
                seen.add(name)
                todo.append((spec.fixed[name][0], frozenset()))
        for name in calls_in(node):
            if name in spec.functions and ("f", name) not in seen:
                seen.add(("f", name))
                args, body, _ = spec.functions[name]
                todo.append((body, frozenset(args)))
    return out


def check(spec) -> None:
    """The DAE's structure, before anything is traced (see the module docstring)."""
    alg = list(spec.algebraic)
    cons = spec.constraints
    if cons and not alg:
        raise spec.error(
            cons[0][1],
            "an algebraic constraint (0 = ...) without a solv variable: a DAE needs one "
            "'solv name=guess' per constraint",
            "dae",
        )
    if alg and not cons:
        raise spec.error(
            spec.algebraic[alg[0]][1],
            f"solv {alg[0]} without an algebraic constraint (0 = ...)",
            "dae",
        )
    if len(cons) != len(alg):
        raise spec.error(
            cons[0][1],
            f"{len(cons)} algebraic constraints (0 = ...) but {len(alg)} solv variables "
            f"({', '.join(alg)}): a DAE needs one per constraint",
            "dae",
        )
    # Structural index 1: every constraint involves a solv variable, and the incidence
    # admits one distinct variable per constraint (a perfect matching), so the Jacobian
    # dg/dz is not singular for every value of its entries.
    alg_set = set(alg)
    incidence = []
    for tree, line in cons:
        hit = sorted(_reach(spec, tree) & alg_set, key=alg.index)
        if not hit:
            raise spec.error(
                line,
                "this algebraic constraint (0 = ...) involves no solv variable: it constrains "
                "the differential variables alone (a DAE of index 2 or higher); jaxphase solves "
                "semi-explicit index-1 DAEs, where the constraints determine the solv variables",
                "dae index",
            )
        incidence.append(hit)
    unmatched = _unmatched(incidence)
    if unmatched is not None:
        raise spec.error(
            cons[unmatched][1],
            "the algebraic constraints are structurally singular in the solv variables "
            f"({', '.join(alg)}): they cannot determine one variable each (index 2 or higher, "
            "or a missing constraint)",
            "dae index",
        )
    for g in spec.globals:
        trees = [("condition", g.condition)] + [(f"{n}=", tr) for n, tr in g.assignments]
        for what, tree in trees:
            bad = sorted(_reach(spec, tree) & alg_set)
            if bad:
                raise spec.error(
                    g.line,
                    f"the global's {what} reads the algebraic variable {bad[0]!r}: events and "
                    "resets of DAE models must use the differential variables",
                    "dae",
                )
    if spec.globals and uses_time(spec):
        raise spec.error(
            spec.globals[0].line,
            "a model with a global event whose algebraic constraints use t is not autonomous: "
            "not supported",
            "global",
        )
    cost = _cost(spec)
    total = sum(_tree_cost(tree, spec, cost) for tree, _ in cons)
    if total > MAX_OPERATIONS:
        raise spec.error(
            cons[0][1],
            f"the algebraic constraints expand to {total:.3g} operations with their functions "
            f"inlined (limit {MAX_OPERATIONS})",
            "size",
        )


def _unmatched(incidence):
    """The index of a constraint left without a variable by a maximum matching (Kuhn's
    augmenting paths, found breadth-first without recursion), or None for a perfect one."""
    owner: dict = {}  # variable -> constraint
    var_of: dict = {}  # constraint -> variable
    for c in range(len(incidence)):
        parent: dict = {}  # variable -> the constraint whose search reached it
        queue, head, free = [c], 0, None
        while head < len(queue) and free is None:
            k = queue[head]
            head += 1
            for v in incidence[k]:
                if v in parent:
                    continue
                parent[v] = k
                if v not in owner:
                    free = v
                    break
                queue.append(owner[v])
        if free is None:
            return c
        v = free
        while True:  # flip the alternating path back to c
            k = parent[v]
            prev = var_of.get(k)
            owner[v], var_of[k] = k, v
            if k == c:
                break
            v = prev
    return None


def uses_time(spec) -> bool:
    """Whether a constraint reads ``t`` (the right-hand side then depends on time)."""
    uses = time_uses(spec)
    return any(_tree_uses_t(tree, set(), uses) for tree, _ in spec.constraints)


# -- translation --------------------------------------------------------------------------------


def solver_fn(spec):
    """``solve(t, y, params) -> z`` (shape ``(m,)``, NaN where the Newton solve fails) for a
    1-D state ``y``."""
    names = list(spec.algebraic)
    guesses = [spec.algebraic[n][0] for n in names]
    trees = [tree for tree, _ in spec.constraints]

    def residual(z, args):
        t, y, params = args
        scope = _Scope(spec, t, {}, {**params, **{n: z[i] for i, n in enumerate(names)}}, y=y)
        return jnp.stack([jnp.reshape(jnp.asarray(evaluate(tr, scope), float), ()) for tr in trees])

    def newton(args):
        t, y, params = args
        scope = _Scope(spec, t, {}, params, y=y)
        z0 = jnp.stack(
            [jnp.reshape(jnp.asarray(evaluate(g, scope), dtype=float), ()) for g in guesses]
        )

        def cond(carry):
            _, k, done = carry
            return (k < MAX_NEWTON_STEPS) & jnp.invert(done)

        def body(carry):
            z, k, _ = carry
            f, jac = residual(z, args), jax.jacfwd(residual)(z, args)
            dz = jnp.linalg.solve(jac, f)
            z_new = z - dz
            # Converged when the correction is small against the largest algebraic value
            # (the error of z_new is then of the order of its square: rounding); a NaN or
            # infinite step (a singular Jacobian, a field that is not defined there) ends the
            # loop, and the result is checked below.
            small = jnp.max(jnp.abs(dz)) <= NEWTON_RTOL * jnp.max(jnp.abs(z_new)) + NEWTON_ATOL
            bad = jnp.invert(jnp.all(jnp.isfinite(z_new)))
            return z_new, k + 1, small | bad

        z, _, done = jax.lax.while_loop(cond, body, (z0, jnp.array(0), jnp.array(False)))
        ok = done & jnp.all(jnp.isfinite(z))
        return jnp.where(ok, z, jnp.nan)

    # The root's derivative is the implicit-function one, dz = -(dg/dz)^-1 dg/d(t, y, p): the
    # loop above is not differentiated (its iteration count varies), and the derivative is
    # exact at the root whatever the number of steps. NaN where the solve failed.
    root = jax.custom_jvp(newton)

    @root.defjvp
    def _root_jvp(primals, tangents):
        (args,), (dargs,) = primals, tangents
        z = root(args)
        jac = jax.jacfwd(residual)(z, args)
        _, dg = jax.jvp(lambda a: residual(z, a), (args,), (dargs,))
        return z, -jnp.linalg.solve(jac, dg)

    def solve(t, y, params):
        return root((jnp.asarray(t, dtype=float), y, params))

    return solve


def _batched(solve, n):
    """``solve`` over states of shape ``(..., n)`` and times broadcast to their batch axes."""

    def fn(t, y, params):
        y = jnp.asarray(y, dtype=float)
        batch = y.shape[:-1]
        if not batch:
            return solve(t, y, params)
        tt = jnp.broadcast_to(jnp.asarray(t, dtype=float), batch).reshape(-1)
        z = jax.vmap(lambda ti, yi: solve(ti, yi, params))(tt, y.reshape(-1, n))
        return z.reshape(batch + z.shape[-1:])

    return fn


def vector_field_fn(spec):
    """``fn(t, y, params) -> dy/dt`` of the differential variables, the algebraic ones solved
    for first (NaN where that solve fails)."""
    base = _ode_field(spec)
    solve = solver_fn(spec)
    names = list(spec.algebraic)
    n = len(spec.states)
    batched = _batched(solve, n)

    def fn(t, y, params):
        if jnp.ndim(y) == 1:
            z = solve(t, y, params)
            return base(t, y, {**params, **{k: z[i] for i, k in enumerate(names)}})
        # translate's batched form: states on the first axis, batch axes after
        z = batched(t, jnp.moveaxis(y, 0, -1), params)
        return base(t, y, {**params, **{k: z[..., i] for i, k in enumerate(names)}})

    return fn


def aux_names(spec) -> tuple:
    """The model's aux outputs: the file's, then each algebraic variable not already one."""
    return tuple(spec.aux) + tuple(k for k in spec.algebraic if k not in spec.aux)


def aux_function(spec):
    """``aux(t, y, params)`` (``y`` of shape ``(..., n)``): the file's aux outputs, evaluated
    with the algebraic variables solved at each state, and the algebraic variables."""
    names = list(spec.algebraic)
    batched = _batched(solver_fn(spec), len(spec.states))
    base = aux_fn(spec) if spec.aux else None

    def fn(t, y, params):
        y = jnp.asarray(y, dtype=float)
        z = batched(t, y, params)
        zs = {k: z[..., i] for i, k in enumerate(names)}
        out = {} if base is None else base(t, y, {**params, **zs})
        for k in names:
            out.setdefault(k, zs[k])
        return out

    return fn
