"""Kernels without host callbacks, so that JAX's persistent compilation cache stores them.

JAX does not write a compiled kernel that contains a host callback to the persistent cache
(``jax._src.compiler._cache_write``: "because it uses host callbacks"), so every process
compiles it again. jaxphase's kernels use ``throw=False`` in diffrax and optimistix and turn
failures into status codes; the host callbacks that remain come from diffrax's run-time
validation of its *inputs* inside ``diffeqsolve``: traced ``SaveAt(ts=...)`` must be increasing
and inside ``[t0, t1]``, and a traced ``dt0`` must point from ``t0`` to ``t1``. These checks run
whatever ``throw`` says, as ``equinox.internal.error_if``, which raises from the host.

Derivatives: `find_limit_cycle` and `phase_function` have their own derivative rules (custom
JVPs, traced by the caller's ``jax.grad``/``jax.jvp`` outside the kernels' own traces); the rules
are decorated too. Nothing differentiates through optimistix (whose implicit derivative solved
with lineax's ``throw=True``, a host callback, in reverse mode).

`no_host_checks` traces a kernel with those input checks in equinox's ``on_error="nan"`` mode:
a violated check makes the checked save times NaN (no callback) and the solve's outputs not
finite (tests/test_hostchecks.py: a decreasing ``SaveAt(ts)`` gives inf), which the kernels'
finiteness checks turn into failure statuses. Nothing is dropped: the
checks stay in the kernel, they report through the kernel's statuses instead of the host. The
save times and steps jaxphase passes are valid by construction (increasing grids inside the
span, ``dt0`` of the span's sign), so in practice the checks never fire.

Scope: only while the decorated function is traced, only the ``error_if`` of diffrax's
``_integrate`` module (the stand-in below), and under a lock, so a user's own diffrax calls
outside jaxphase's kernels keep diffrax's raising checks. A private attribute of diffrax is
swapped: the detector test (tests/test_hostchecks.py) fails if an upgrade moves it.
"""

from __future__ import annotations

import functools
import threading

import diffrax._integrate as _dfx_integrate
import equinox as eqx
import equinox.internal as eqxi


class _NanInputChecks:
    """``equinox.internal`` as diffrax's integrator sees it inside `no_host_checks`: the same
    module, except that ``error_if`` makes the checked value NaN instead of raising on the host."""

    def __getattr__(self, name):
        return getattr(eqxi, name)

    @staticmethod
    def error_if(x, pred, msg):
        return eqx.error_if(x, pred, msg, on_error="nan")


# (module, attribute, stand-in) while a kernel is traced.
_PATCHES = ((_dfx_integrate, "eqxi", _NanInputChecks()),)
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
