"""`ODEFileNoisyOscillator`: an XPPAUT .ode file with ``wiener`` noise, as an SDE.

XPPAUT's ``wiener w`` is a quantity that the integrator sets, once per step of size ``dt``
and for all the stages of that step, to ``N(0, 1) / sqrt(dt)`` (markov.c, ``set_wieners``).
With XPPAUT's documented method for noise (``euler``) the step is

    x_{k+1} = x_k + dt f(x_k, w = N / sqrt(dt)) = x_k + f(x_k) dt + g(x_k) sqrt(dt) N

when the right-hand side is ``f(x) + g(x) w``: the Euler–Maruyama step of the Itô SDE
``dx = f(x) dt + g(x) dW``. So a file with ``wiener w1 ... wm`` is read as

    dx = f(t, x) dt + G(t, x) dW,      f = rhs(w = 0),  G = d rhs / d w  (n x m),

exact, not estimated: ``G`` is the forward-mode derivative of the file's right-hand side with
respect to the wieners at ``w = 0``, which is the coefficient expression itself because the
wieners enter linearly. Linearity is checked on the expression trees at load time
(`check_linear`): a wiener inside a function other than ``+ - *`` and division *of* it (``w^2``,
``sin(w)``, ``1/w``, ``if(w>0)``, ``heav(w)``, a table of it) is refused with its line. The
noise is additive (``G`` constant, ``model.additive``) when no coefficient of a wiener reads a
state or ``t``. (XPPAUT's Runge–Kutta holds ``w`` over the four stages, which for
state-dependent noise converges to the Stratonovich reading instead; XPPAUT's examples with
noise ask for ``euler``.)
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from .._models.base import AbstractOscillator
from .._stochastic.noise import AbstractNoisyOscillator
from .expr import Binary, Call, If, Index, IPrime, JNum, Name, Num, Shift, Sum, Unary, to_text
from .translate import BUILTINS

# An abstract value: (degree in the wieners: 0 or 1, reads a state or t, the wiener
# coefficient reads a state or t). Degree 2 (nonlinear) is refused where it arises.
_CONST = (0, False, False)
_STATE = (0, True, False)
_WIENER = (1, False, False)

_EVAL, _APPLY, _STORE, _COMBINE = 0, 1, 2, 3


class _Nonlinear(Exception):
    pass


def _add(a, b):
    d = max(a[0], b[0])
    return (d, a[1] or b[1], (a[0] == 1 and a[2]) or (b[0] == 1 and b[2]))


def _mul(a, b):
    d = a[0] + b[0]
    if d > 1:
        raise _Nonlinear("a product of wieners")
    if d == 1:
        lin, other = (a, b) if a[0] == 1 else (b, a)
        return (1, a[1] or b[1], lin[2] or other[1])
    return (0, a[1] or b[1], False)


def _div(a, b):
    if b[0]:
        raise _Nonlinear("a division by a wiener")
    return (a[0], a[1] or b[1], a[0] == 1 and (a[2] or b[1]))


def _combine(node, vals):
    if isinstance(node, Unary):
        return vals[0]
    if isinstance(node, Binary):
        a, b = vals
        if node.op in ("+", "-"):
            return _add(a, b)
        if node.op == "*":
            return _mul(a, b)
        if node.op == "/":
            return _div(a, b)
        if a[0] or b[0]:
            raise _Nonlinear(f"a wiener under {node.op!r}")
        return (0, a[1] or b[1], False)
    if isinstance(node, If):
        c, a, b = vals
        if c[0]:
            raise _Nonlinear("a wiener in the condition of an if")
        d = max(a[0], b[0])
        coef = (a[0] == 1 and a[2]) or (b[0] == 1 and b[2]) or (d == 1 and c[1])
        return (d, a[1] or b[1] or c[1], coef)
    # a built-in or a table: nonlinear in its arguments
    if any(v[0] for v in vals):
        raise _Nonlinear(f"a wiener inside {node.name}(...)")
    return (0, any(v[1] for v in vals), False)


def check_linear(spec) -> bool:
    """Check that every state equation is affine in the wieners (raising `ODEFileError` naming
    the line otherwise) and return whether the noise is additive (no wiener coefficient reads a
    state or ``t``). Iterative (no recursion): user functions are inlined at each call, fixed
    quantities are analysed once."""
    wieners = {w for w, _ in spec.wieners}
    states = {n for n, _, _ in spec.states}
    known = set(spec.params) | set(spec.numbers) | set(spec.derived) | {"pi"}
    fixed: dict = {}
    additive = True
    for name, tree, line in spec.states:
        try:
            v = _analyse(spec, tree, wieners, states, known, fixed)
        except _Nonlinear as e:
            raise spec.error(
                line,
                f"in {name}': the wiener noise must enter linearly (f(x) + g(x) w: an SDE "
                f"dx = f dt + g dW), found {e} in {to_text(tree, 60)}",
                "wiener",
            ) from None
        additive = additive and not (v[0] == 1 and v[2])
    return additive


def _analyse(spec, root, wieners, states, known, fixed):
    todo = [(_EVAL, root, None)]
    vals: list = []
    while todo:
        what, node, env = todo.pop()
        if what == _EVAL:
            if isinstance(node, (Num, IPrime, JNum)):
                vals.append(_CONST)
            elif isinstance(node, Name):
                n = node.name
                if env is not None and n in env:
                    vals.append(env[n])
                elif n in wieners:
                    vals.append(_WIENER)
                elif n in states or n == "t":
                    vals.append(_STATE)
                elif n in known:
                    vals.append(_CONST)
                elif n in fixed:
                    vals.append(fixed[n])
                else:  # a fixed quantity: analysed once, then kept
                    todo.append((_STORE, n, None))
                    todo.append((_EVAL, spec.fixed[n][0], None))
            elif isinstance(node, Shift):
                targets = sorted(node.targets)
                todo.append((_COMBINE, len(targets), env))
                todo.extend((_EVAL, Name(t), None) for t in targets)
            elif isinstance(node, Sum):  # a sum of affine terms is affine
                todo.append((_EVAL, node.body, env))
            elif isinstance(node, Index):
                raise _Nonlinear(f"an array template {to_text(node)}")  # pragma: no cover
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
                todo.extend((_EVAL, k, env) for k in reversed(kids))
            else:  # pragma: no cover
                raise TypeError(node)
        elif what == _APPLY:
            k = (
                len(node.args)
                if isinstance(node, Call)
                else {Unary: 1, Binary: 2, If: 3}[type(node)]
            )
            args = vals[len(vals) - k :]
            del vals[len(vals) - k :]
            if isinstance(node, Call) and node.name in spec.functions and node.name not in BUILTINS:
                fargs, tree, _ = spec.functions[node.name]
                todo.append((_EVAL, tree, dict(zip(fargs, args))))
            else:
                vals.append(_combine(node, args))
        elif what == _COMBINE:
            k = node
            args = vals[len(vals) - k :]
            del vals[len(vals) - k :]
            out = _CONST
            for a in args:
                out = _add(out, a)
            vals.append(out)
        else:  # _STORE
            fixed[node] = vals[-1]
    return vals[0]


class ODEFileNoisyOscillator(AbstractNoisyOscillator):
    """A noisy model read from an XPPAUT .ode file with ``wiener`` lines (final).

    Made by [`jaxphase.load_ode`][] for a file with ``wiener w1, ..., wm``: the Itô SDE

        dx = f(t, x) dt + G(t, x) dW,   f = rhs(w = 0),   G = d rhs / d w   (n x m)

    with ``W`` an ``m``-dimensional standard Wiener process: XPPAUT's reading (it sets each
    wiener to ``N(0, 1) / sqrt(dt)`` every step; with ``meth=euler`` that is this SDE's
    Euler–Maruyama step). The wieners must enter linearly (checked at load time).

    Attributes:
        oscillator: the deterministic part, an `ODEFileOscillator` whose vector field is the
            drift ``f`` (the file with every wiener set to 0): it goes through every
            deterministic verb (`find_limit_cycle`, `phase_response`, `isochron_map` ...).
        wiener_names: the wieners, in file order (the columns of ``G``).
        additive: whether ``G`` is constant (no coefficient of a wiener reads a state or
            ``t``). Then ``diffusion_matrix`` is ``G`` and every scheme applies (`SRA1Scheme`
            by default); otherwise ``diffusion(t, y)`` is ``G(t, y)`` and only
            `EulerMaruyamaScheme` (Itô) integrates it (the others raise ``ValueError``).
        params: the file's parameters (those of ``oscillator``).

    Example:
        >>> noisy = jp.load_ode("fhn_noise.ode", period_hint=25.0)  # @ total=1000 otherwise
        >>> noisy.diffusion_matrix                 # [[0.1], [0.0]]: dv/dt = f(v)-w+I_0+sig*n
        >>> cycle = jp.find_limit_cycle(noisy.oscillator)
        >>> rt = jp.return_times(noisy, [jp.LinearSection(...)], key=jax.random.key(0), ...)
    """

    model: AbstractOscillator  # an ODEFileOscillator (model.py imports this module)
    full_fn: object = eqx.field(static=True)
    wiener_names: tuple[str, ...] = eqx.field(static=True)
    is_additive: bool = eqx.field(static=True)

    def __init__(self, model, full_fn, wiener_names, additive):
        self.model = model
        self.full_fn = full_fn
        self.wiener_names = tuple(wiener_names)
        self.is_additive = bool(additive)

    @property
    def oscillator(self):
        return self.model

    @property
    def params(self) -> dict:
        return self.model.params

    @property
    def source(self) -> str:
        return self.model.source

    @property
    def additive(self) -> bool:
        return self.is_additive

    # The file's attributes, those of the deterministic part (docs/coming-from-xppaut.md).
    # (not ``aux_names``: for a noisy model those name auxiliary noise processes of the
    # extended state, which a file has none of; the file's aux outputs are
    # ``oscillator.aux_names``)
    @property
    def options(self) -> tuple[tuple[str, str], ...]:
        return self.model.options

    @property
    def sets(self) -> tuple[str, ...]:
        return self.model.sets

    @property
    def notes(self) -> tuple[str, ...]:
        return self.model.notes

    @property
    def explicit_time(self) -> bool:
        return self.model.explicit_time

    @property
    def xpp_method(self) -> str:
        return self.model.xpp_method

    def drift(self, t, y, args=None) -> Float[Array, " n"]:
        return self.model.vector_field(t, y, args)

    def diffusion(self, t, y, args=None) -> Float[Array, "n m"]:
        """``G(t, y) = d rhs / d w`` at ``w = 0`` (exact: the wieners enter linearly)."""
        y = jnp.asarray(y, dtype=float)
        names = self.wiener_names
        params = self.model.params

        def rhs(w):
            p = {**params, **{k: w[i] for i, k in enumerate(names)}}
            return jnp.asarray(self.full_fn(t, y, p), dtype=y.dtype)

        return jax.jacfwd(rhs)(jnp.zeros(len(names), dtype=y.dtype))

    @property
    def diffusion_matrix(self) -> Float[Array, "n m"]:
        """The constant noise matrix ``G`` (additive noise only; ``ValueError`` otherwise)."""
        if not self.is_additive:
            raise ValueError(
                f"{self.source}: the noise depends on the state (G(t, y) dW): use "
                "model.diffusion(t, y); schemes for additive noise do not apply"
            )
        return self.diffusion(0.0, self.model.default_y0)

    @property
    def noise_dim(self) -> int:
        return len(self.wiener_names)

    def aux(self, t, y) -> dict:
        """The file's ``aux`` outputs with the noise off."""
        return self.model.aux(t, y)

    def parameters(self) -> dict:
        return self.model.parameters()


def zero_wieners(fn, names):
    """``fn(t, y, params)`` with every wiener set to 0 (the drift; aux outputs)."""
    zeros = {k: 0.0 for k in names}

    def drift(t, y, params):
        return fn(t, y, {**params, **zeros})

    return drift


def noisy_model(spec, oscillator_class, params, *, y0, period_hint, options, file):
    """The `ODEFileNoisyOscillator` of a parsed, checked spec with wieners (``load_ode``);
    ``oscillator_class`` is `ODEFileOscillator` (passed in: model.py imports this module)."""
    from .translate import aux_fn, explicit_time, vector_field_fn

    if spec.globals:
        raise spec.error(
            spec.globals[0].line,
            "a global event in a model with wiener noise is not supported",
            "global",
        )
    additive = check_linear(spec)
    names = tuple(w for w, _ in spec.wieners)
    full = vector_field_fn(spec)
    model = oscillator_class(
        zero_wieners(full, names),
        params,
        y0=y0,
        period_hint=period_hint,
        names=[n for n, _, _ in spec.states],
        source=file,
        aux_names=tuple(spec.aux),
        aux_function=zero_wieners(aux_fn(spec), names) if spec.aux else None,
        options=tuple(sorted(options.items())),
        sets=tuple(spec.sets),
        notes=tuple(spec.notes),
        explicit_time=explicit_time(spec),
    )
    return ODEFileNoisyOscillator(model, full, names, additive)
