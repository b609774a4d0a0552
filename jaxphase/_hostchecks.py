"""Kernels without host callbacks, so that JAX's persistent compilation cache stores them.

JAX does not write a compiled kernel that contains a host callback to the persistent cache
(``jax._src.compiler._cache_write``: "because it uses host callbacks"), so every process
compiles it again. jaxphase's kernels use ``throw=False`` in diffrax and optimistix and turn
failures into status codes; the host callbacks that remain come from diffrax's run-time
validation of its *inputs* inside ``diffeqsolve``: traced ``SaveAt(ts=...)`` must be increasing
and inside ``[t0, t1]``, and a traced ``dt0`` must point from ``t0`` to ``t1``. These checks run
whatever ``throw`` says, as ``equinox.internal.error_if``, which raises from the host. And
optimistix's implicit differentiation of a root find (the derivative of Newton shooting) solves
its linear system with lineax's default ``throw=True``: another host callback, in every gradient.

`no_host_checks` traces a kernel with those input checks in equinox's ``on_error="nan"`` mode:
a violated check makes the checked value NaN (no callback), the solve then returns NaN, and the
kernel's own finiteness and result checks give the failure status. Nothing is dropped: the
checks stay in the kernel, they report through the kernel's statuses instead of the host. The
save times and steps jaxphase passes are valid by construction (increasing grids inside the
span, ``dt0`` of the span's sign), so in practice the checks never fire.

Scope: only while the decorated function runs (it is traced then, and under ``jax.grad`` of a
caller its derivative rules run then too), only the ``error_if`` of diffrax's ``_integrate``
module and the ``linear_solve`` of optimistix's ``_ad`` module (the stand-ins below), and under
a lock, so a user's own diffrax and optimistix calls outside jaxphase keep their raising checks.
Private attributes of diffrax and optimistix are swapped: the detector test
(tests/test_hostchecks.py) fails if an upgrade moves them.
"""

from __future__ import annotations

import functools
import threading

import diffrax._integrate as _dfx_integrate
import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
import lineax as lx
import optimistix._ad as _optx_ad


class _NanInputChecks:
    """``equinox.internal`` as diffrax's integrator sees it inside `no_host_checks`: the same
    module, except that ``error_if`` makes the checked value NaN instead of raising on the host."""

    def __getattr__(self, name):
        return getattr(eqxi, name)

    @staticmethod
    def error_if(x, pred, msg):
        return eqx.error_if(x, pred, msg, on_error="nan")


class _NanLinearSolves:
    """``lineax`` as optimistix's implicit differentiation sees it inside `no_host_checks`: a
    failed linear solve in the derivative of a root find (a singular Jacobian) gives a NaN
    derivative instead of raising on the host. The NaN is a product with the solution, which
    keeps the tangent linear (reverse mode transposes it)."""

    def __getattr__(self, name):
        return getattr(lx, name)

    @staticmethod
    def linear_solve(operator, vector, solver=lx.AutoLinearSolver(well_posed=True), **kwargs):
        throw = kwargs.pop("throw", True)
        sol = lx.linear_solve(operator, vector, solver, throw=False, **kwargs)
        if not throw:
            return sol
        factor = jnp.where(sol.result == lx.RESULTS.successful, 1.0, jnp.nan)
        value = jax.tree_util.tree_map(lambda v: v * factor.astype(v.dtype), sol.value)
        return eqx.tree_at(lambda s: s.value, sol, value)


# (module, attribute, stand-in) while a kernel is traced.
_PATCHES = (
    (_dfx_integrate, "eqxi", _NanInputChecks()),
    (_optx_ad, "lx", _NanLinearSolves()),
)
_LOCK = threading.RLock()


def no_host_checks(fn):
    """Decorate a function that is traced by ``jax.jit``/``eqx.filter_jit`` (put it under the
    jit decorator) so that the diffrax solves it traces contain no host callback (see the module
    docstring). Nesting is fine.

    Example:
        >>> @eqx.filter_jit
        ... @no_host_checks
        ... def kernel(model, T): ...
    """

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with _LOCK:
            saved = [getattr(mod, name) for mod, name, _ in _PATCHES]
            for mod, name, proxy in _PATCHES:
                setattr(mod, name, proxy)
            try:
                return fn(*args, **kwargs)
            finally:
                for (mod, name, _), old in zip(_PATCHES, saved):
                    setattr(mod, name, old)

    return wrapper
