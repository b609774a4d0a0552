"""Exported kernels: a second process skips tracing, not only XLA compilation.

JAX's persistent compilation cache (`jaxphase._config`) stores compiled XLA executables, but
each process must still *trace* a kernel to find its cache key: for `find_limit_cycle` that is
4-5 s of Python (diffrax's solver stages, Newton, the sampling solves), more than the cached
compile it then skips. `exported_jit` keeps the traced kernel too, as a serialized
``jax.export.Exported`` (StableHLO) in ``<cache dir>/exported/``. A later call with the same
static configuration and the same argument shapes deserializes it (milliseconds), and the
compiled executable then comes from the persistent cache.

When it is safe to reuse a stored kernel (anything else takes the plain ``eqx.filter_jit``):

- every argument that is not an array is of a known kind: jaxphase's, diffrax's, equinox's,
  optimistix's or lineax's own modules and classes, Python scalars, strings, enums, and
  functions defined at the top level of those packages (and of jax and numpy). A user's own model class (whose
  vector field could change between sessions without its name changing) is never exported;
- the key holds the whole static configuration (the tree structure with its static fields),
  every array's shape, dtype and weak type, the versions of jax, jaxlib, diffrax, equinox,
  optimistix and lineax, the x64 flag, the backend, and a fingerprint of jaxphase's own source
  files (so an edited checkout never reuses a kernel of the old code);
- none of the arrays is sharded over several devices;
- the kernel exports at all (one with a host callback does not; it then runs as usual).

Under a transformation the stored program stands in only where it is exact: inside a caller's
``jit`` (the arguments are tracers) the call becomes the stored program, which the caller's
compilation inlines; under ``vmap`` the Python function itself is batched
(``jax.custom_batching.custom_vmap``). A first derivative (``grad``, ``jvp``, ``jacrev``,
``jacfwd``, also of a jitted caller) uses two more stored programs, the kernel's JVP and VJP,
exported at the first derivative next to the kernel (``<key>.<inputs>.jvp.jxp``,
``<key>.<inputs>.vjp.jxp``, for the set of inputs that have a tangent; the others, as a
cycle's first guess, are constants of the programs):
the JVP is a linear map whose transpose is the VJP (``lax.custom_linear_solve`` carries such a
pair), so reverse mode runs the stored VJP instead of tracing and transposing the kernel's
Python function again in every process (the adjoint PRC's reverse pass was 2.5 s of each
gradient query). Both are ``jax.jvp`` / ``jax.vjp`` of the same function, so derivatives are
those without the store (to rounding). A kernel with no forward mode (a ``custom_vjp`` inside,
as diffrax's checkpointed adjoint) gets only the VJP and a forward map that raises if it is
ever run. Second and higher derivatives, and derivatives under ``vmap``, differentiate the
Python function (``jax.custom_jvp`` rule), exactly as without the store.

Files are written atomically (a temporary name, then ``os.replace``) and a file that cannot be
read is ignored and rewritten. ``JAXPHASE_EXPORT=0`` (or ``off``) turns this off; it is also off
whenever the compilation cache is off (``JAXPHASE_CACHE_DIR=off``).
"""

from __future__ import annotations

import enum
import functools
import hashlib
import importlib.metadata
import math
import os
import pickle
import tempfile
import threading
import types

import equinox as eqx
import jax
import numpy as np
from jax.custom_batching import custom_vmap
from jax.custom_derivatives import SymbolicZero

_SAFE_PACKAGES = (
    "jaxphase",
    "diffrax",
    "equinox",
    "optimistix",
    "lineax",
    "jax",
    "jaxlib",
    "numpy",
    "builtins",
)
_SCALARS = (bool, int, float, complex, str, bytes, type(None), np.generic, np.dtype)
_LOCK = threading.RLock()  # re-entrant: a stored kernel may call another while it is traced
#: In-process memo: key -> the jitted call of the exported kernel (or None: not exportable).
_LOADED: dict[str, object] = {}
#: Counters for tests and benchmarks: exported (traced and written), loaded (read from disk),
#: reused (in-process memo), bypassed (not eligible).
stats = {"exported": 0, "loaded": 0, "reused": 0, "bypassed": 0, "failed": 0}


def _enabled_dir() -> str | None:
    if os.environ.get("JAXPHASE_EXPORT", "1").strip().lower() in ("0", "off", "false", "no"):
        return None
    from . import _config

    if _config._CACHE is None or jax.config.jax_compilation_cache_dir != _config._CACHE:
        return None
    return os.path.join(_config._CACHE, "exported")


@functools.cache
def _environment() -> str:
    """Versions, flags and jaxphase's source fingerprint: part of every key."""
    parts = [f"x64={jax.config.jax_enable_x64}", f"backend={jax.default_backend()}"]
    for dist in ("jax", "jaxlib", "diffrax", "equinox", "optimistix", "lineax"):
        try:
            parts.append(f"{dist}={importlib.metadata.version(dist)}")
        except importlib.metadata.PackageNotFoundError:
            parts.append(f"{dist}=?")
    root = os.path.dirname(os.path.abspath(__file__))
    digest = hashlib.sha256()
    for folder, dirs, files in sorted(os.walk(root)):
        dirs.sort()
        for name in sorted(files):
            if name.endswith(".py"):
                path = os.path.join(folder, name)
                with open(path, "rb") as fh:
                    digest.update(path[len(root) :].encode() + b"\0" + fh.read())
    parts.append("src=" + digest.hexdigest())
    return ";".join(parts)


def _safe_module(mod: str | None) -> bool:
    return mod is not None and (mod.split(".")[0] in _SAFE_PACKAGES)


def _safe_leaf(x) -> bool:
    if isinstance(x, _SCALARS) or isinstance(x, enum.Enum):
        return True
    if isinstance(x, np.ndarray) or eqx.is_array(x):
        # An array held where it is static (inside a partial, a static field): its repr is
        # summarized past a thousand entries, so it cannot be part of a key.
        return False
    if isinstance(x, functools.partial):
        parts = (x.func, *x.args, *x.keywords.values())
        return all(_safe_leaf(a) for a in parts)
    if _named(x):
        return _safe_module(x.__module__) and "<" not in x.__qualname__
    # Other objects of the known packages (diffrax's sentinels, equinox's `Missing`) are keyed by
    # their repr, where it names no memory address.
    return _safe_module(type(x).__module__) and " at 0x" not in repr(x)


def _named(x) -> bool:
    """A function or class (also jitted functions and builtins), known by module and name."""
    return (
        callable(x)
        and isinstance(getattr(x, "__qualname__", None), str)
        and isinstance(getattr(x, "__module__", None), str)
    )


def _safe_tree(td) -> bool:
    data = td.node_data()
    if data is not None:
        kind, aux = data
        if not _safe_module(getattr(kind, "__module__", None)):
            return False
        if isinstance(aux, tuple) and not all(_safe_aux(a) for a in aux):
            return False
    return all(_safe_tree(c) for c in td.children())


def _safe_aux(a) -> bool:
    if isinstance(a, tuple | list):
        return all(_safe_aux(b) for b in a)
    if isinstance(a, dict):
        return all(_safe_aux(b) for b in a.values())
    return _safe_leaf(a)


def _key(name: str, leaves, treedef) -> str | None:
    """The stored kernel's key, or None where a leaf or node is not of a known kind."""
    if not _safe_tree(treedef):
        return None
    desc = [name, _environment(), str(treedef)]
    for x in leaves:
        if eqx.is_array(x):
            if not isinstance(x, jax.core.Tracer):
                sharding = getattr(x, "sharding", None)
                if sharding is not None and len(sharding.device_set) > 1:
                    return None
            desc.append(f"A{tuple(x.shape)}{x.dtype}{'w' if _weak(x) else ''}")
        elif _safe_leaf(x):
            desc.append("S" + _stable_repr(x))
        else:
            return None
    return hashlib.sha256("\n".join(desc).encode()).hexdigest()


def _stable_repr(x) -> str:
    if isinstance(x, functools.partial):
        kw = {k: _stable_repr(v) for k, v in sorted(x.keywords.items())}
        return f"partial({_stable_repr(x.func)},{[_stable_repr(a) for a in x.args]},{kw})"
    if isinstance(x, float):
        return float.hex(x)
    if _named(x) and not isinstance(x, _SCALARS):
        return f"{type(x).__qualname__}:{x.__module__}.{x.__qualname__}"
    return f"{type(x).__qualname__}:{x!r}"


class _Slot:
    """Where an array of the output goes back (a stored output's skeleton)."""


def _write(path: str, payload: bytes) -> None:
    folder = os.path.dirname(path)
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(payload)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _uncommitted(x):
    """``x`` as a plain jit output would be: not committed to its device. A deserialized
    kernel's outputs are committed to the device it ran on, and a committed array cannot meet a
    batch sharded over several devices in one call (``asymptotic_phase(..., devices="all")``
    with the cycle of `find_limit_cycle`). Same buffers, no copy; through a private constructor
    of jax (a host copy if that ever moves; tests/test_aot.py checks it)."""
    if not getattr(x, "_committed", False):
        return x
    if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):  # a typed key: unwrap, rewrap
        impl = jax.random.key_impl(x)
        return jax.random.wrap_key_data(_uncommitted(jax.random.key_data(x)), impl=impl)
    try:
        from jax._src.array import ArrayImpl

        return ArrayImpl(x.aval, x.sharding, x._arrays, committed=False)
    except Exception:  # pragma: no cover - a jax that moved its internals
        return jax.numpy.asarray(np.asarray(x))


def _flat_fn(fn, leaves, treedef):
    """``fn`` as a function of the array leaves of its arguments, returning its output's array
    leaves (and recording the output's skeleton in ``.skeleton``)."""
    mask = [eqx.is_array(x) for x in leaves]
    static = [None if m else x for x, m in zip(leaves, mask)]
    skeleton = []

    def flat(*arrays):
        it = iter(arrays)
        full = [next(it) if m else s for m, s in zip(mask, static)]
        a, k = jax.tree_util.tree_unflatten(treedef, full)
        out = fn(*a, **k)
        o_leaves, o_def = jax.tree_util.tree_flatten(out)
        if not skeleton:
            skeleton.append(
                jax.tree_util.tree_unflatten(
                    o_def, [_Slot() if eqx.is_array(x) else x for x in o_leaves]
                )
            )
        return [x for x in o_leaves if eqx.is_array(x)]

    flat.skeleton = skeleton
    return flat


def _runner(exported, skeleton_bytes, flat, path=None):
    """``run(arrays)``: the stored kernel on concrete arrays (one compiled call), or, on tracers,
    a call that a surrounding ``jit`` lowers to the stored program. Under ``vmap`` it is ``fn``
    itself that is batched (``flat``: the stored program has no batching rule). A derivative
    of first order uses two more stored programs, the kernel's JVP and VJP (`_derivatives`,
    next to ``path``); higher orders differentiate ``fn`` itself."""
    skeleton = pickle.loads(skeleton_bytes)
    sk_leaves, sk_def = jax.tree_util.tree_flatten(skeleton)
    eager = jax.jit(exported.call)
    # The derivative programs, loaded or exported at the first derivative, per set of inputs
    # that have a tangent.
    lin = {}

    stored = _batchable(exported, flat)

    @jax.custom_jvp
    def traced(*arrays):
        return stored(*arrays)

    def _jvp(primals, tangents):
        # Symbolic zeros: the inputs that are not differentiated (a cycle's first guess, a
        # model's fixed parameters) stay out of the derivative programs. Differentiating them
        # too made the shooting's stored derivative carry four tangents (mu and the guess's
        # three numbers) through every sampling solve where one was needed: measured, 0.4 s of
        # XLA in a cold gradient query (12.1 -> 11.7 s).
        used = tuple(i for i, t in enumerate(tangents) if not isinstance(t, SymbolicZero))
        if path is not None and _first_order(primals):
            if used not in lin:
                lin[used] = _derivatives(flat, primals, path, used)
            if lin[used] is not None:
                return _stored_tangents(lin[used], primals, tangents)
        return jax.jvp(flat, primals, tuple(_instantiate(t) for t in tangents))

    traced.defjvp(_jvp, symbolic_zeros=True)

    def run(arrays):
        if any(isinstance(x, jax.core.Tracer) for x in arrays):
            out = iter(traced(*arrays))
        else:
            out = iter(_uncommitted(x) for x in eager(*arrays))
        return jax.tree_util.tree_unflatten(
            sk_def, [next(out) if isinstance(x, _Slot) else x for x in sk_leaves]
        )

    return run


def _first_order(primals) -> bool:
    """Whether a JVP rule sees the primals of a first-order derivative: concrete arrays or the
    tracers of a ``jit`` (any other tracer is an outer ``jvp``, ``grad`` or ``vmap``, which the
    Python function handles exactly)."""
    from jax._src.interpreters.partial_eval import DynamicJaxprTracer

    return all(not isinstance(x, jax.core.Tracer) or type(x) is DynamicJaxprTracer for x in primals)


def _inexact(x) -> bool:
    return jax.numpy.issubdtype(x.dtype, jax.numpy.inexact)


def _real_dtype(x):
    return jax.numpy.finfo(x.dtype).dtype


def _derivatives(flat, primals, path, used):
    """The stored derivative programs of ``flat`` at these primal shapes, with respect to the
    inputs ``used`` (those with a tangent; the others enter as constants), or ``None`` where
    there is nothing to gain or it cannot be done (no float or complex input or output, mixed
    precisions, export failed): the caller then differentiates ``flat`` itself.

    - ``fwd(*primals) -> [*outputs, *residuals]`` and ``bwd(*residuals, *c)``, the
      differentiated inexact inputs' cotangents for cotangents ``c`` of the inexact outputs:
      ``jax.vjp`` of ``flat`` split at its residuals, as JAX's own reverse mode splits it (the
      forward pass runs once); stored together in ``<key>.<inputs>.vjp.jxp``, ``<inputs>`` a
      hash of the differentiated inputs' positions;
    - ``jvp(*primals, *t)``, the inexact outputs' tangents for tangents ``t`` of those inputs
      (``<key>.<inputs>.jvp.jxp``), or, for a kernel with no forward mode, a stand-in that
      raises if it is ever run.

    Integer and boolean inputs and outputs have no tangent."""
    avals = [jax.ShapeDtypeStruct(x.shape, x.dtype, weak_type=_weak(x)) for x in primals]
    outs = jax.eval_shape(flat, *avals)
    dout = [i for i, x in enumerate(outs) if _inexact(x)]
    live = _live_inputs(flat, avals, [i in set(dout) for i in range(len(outs))])
    din = [i for i in used if _inexact(avals[i]) and live[i]]
    reals = {_real_dtype(avals[i]) for i in din} | {_real_dtype(outs[i]) for i in dout}
    if not din or not dout or len(reals) > 1:
        return None  # (mixed precisions would not share one flat vector)

    def full(vals, idx, like):
        it, idx = iter(vals), set(idx)
        return [
            next(it) if i in idx else np.zeros(x.shape, jax.dtypes.float0)
            for i, x in enumerate(like)
        ]

    def of_din(ps):
        """``flat`` as a function of the differentiated inputs, the others fixed at ``ps``."""

        def f(*d):
            args = list(ps)
            for i, x in zip(din, d):
                args[i] = x
            return flat(*args)

        return f

    def jvp_flat(*args):
        ps, ts = args[: len(avals)], args[len(avals) :]
        _, t_out = jax.jvp(of_din(ps), [ps[i] for i in din], list(ts))
        return [t_out[i] for i in dout]

    res_def = []  # the residuals' tree (the pullback's), from the trace that exports fwd

    def fwd_flat(*ps):
        out, pullback = jax.vjp(of_din(ps), *[ps[i] for i in din])
        res, tree = jax.tree_util.tree_flatten(pullback)
        res_def[:] = [tree]
        return [*out, *res]

    def bwd_flat(*args):
        if not res_def:  # the pair was read from disk: trace fwd once for the residuals' tree
            jax.eval_shape(fwd_flat, *avals)
        n_res = len(args) - len(dout)
        pullback = jax.tree_util.tree_unflatten(res_def[0], list(args[:n_res]))
        return list(pullback(full(args[n_res:], dout, outs)))

    def export_pair():
        fwd = jax.export.export(jax.jit(fwd_flat))(*avals)
        res_avals = fwd.out_avals[len(outs) :]
        c_avals = [jax.ShapeDtypeStruct(outs[i].shape, outs[i].dtype) for i in dout]
        bwd = jax.export.export(jax.jit(bwd_flat))(*res_avals, *c_avals)
        return pickle.dumps({"fwd": bytes(fwd.serialize()), "bwd": bytes(bwd.serialize())})

    # The set of differentiated inputs is part of the programs' names.
    stem = path[:-4] + "." + hashlib.sha256(repr(tuple(din)).encode()).hexdigest()[:12]
    pair = _stored_bytes(export_pair, f"{stem}.vjp.jxp")
    if pair is None:
        return None
    payload = pickle.loads(pair)
    fwd, bwd = (jax.export.deserialize(bytearray(payload[k])) for k in ("fwd", "bwd"))
    jvp = _stored_bytes(
        lambda: bytes(
            jax.export.export(jax.jit(jvp_flat))(*avals, *[avals[i] for i in din]).serialize()
        ),
        f"{stem}.jvp.jxp",
    )
    if jvp is None:
        # A kernel with a custom_vjp inside (diffrax's checkpointed adjoint) has no forward
        # mode at all, and reverse mode never runs the forward map (it is only transposed):
        # a stand-in that fails loudly if anything ever runs it.
        jvp_flat = functools.partial(_no_forward, [outs[i] for i in dout])
        jvp = types.SimpleNamespace(call=jvp_flat)
    else:
        jvp = jax.export.deserialize(bytearray(jvp))
    return dict(
        din=din,
        dout=dout,
        avals=avals,
        outs=outs,
        fwd=_batchable(fwd, fwd_flat),  # (under vmap bwd's residuals then come batched too)
        bwd=_batchable(bwd, bwd_flat),
        jvp=_batchable(jvp, jvp_flat),
    )


def _live_inputs(flat, avals, used_outputs) -> list[bool]:
    """Which inputs of ``flat`` the ``used_outputs`` depend on at all (dead-code analysis of its
    jaxpr, traced once: jit's trace cache holds it from the kernel's export).

    An input they do not depend on has a zero derivative, and is left out of the derivative
    programs: its cotangent is then JAX's symbolic zero, not an array of zeros, and what
    computes its tangent upstream is dead code. Measured: the adjoint PRC kernel does not read
    the cycle's own ``Z``; with ``Z`` among its differentiated inputs, a gradient through
    `find_limit_cycle` and `phase_response` kept the cycle's forward-mode PRC tangent alive
    (compiled and run) only to multiply it by zero."""
    try:
        from jax._src.interpreters import partial_eval as pe

        closed = jax.jit(flat).trace(*avals).jaxpr
        _, live = pe.dce_jaxpr(closed.jaxpr, list(used_outputs))
        if len(live) == len(avals):
            return list(live)
    except Exception:  # a jax whose internals moved: differentiate every input, as before
        pass
    return [True] * len(avals)


def _instantiate(t):
    """A tangent as an array (zeros for a symbolic zero; float0 for an integer input)."""
    if isinstance(t, SymbolicZero):
        return np.zeros(t.aval.shape, t.aval.dtype)
    return t


def _no_forward(like, *args):
    msg = "forward-mode differentiation (jvp, jacfwd) is not supported by this kernel"
    t = jax.numpy.sum(jax.numpy.ravel(args[-1]))
    always = jax.numpy.isnan(t) | ~jax.numpy.isnan(t)  # traced: raised when run, not traced
    return [eqx.error_if(jax.numpy.zeros(x.shape, x.dtype), always, msg) for x in like]


def _batchable(prog, fn):
    """The stored program ``prog`` of ``fn``, batched (``vmap``) as ``fn`` itself."""

    @custom_vmap
    def call(*arrays):
        return list(prog.call(*arrays))

    @call.def_vmap
    def _batched(axis_size, in_batched, *arrays):
        out = jax.vmap(fn, in_axes=[0 if b else None for b in in_batched])(*arrays)
        return out, [True] * len(out)

    return call


def _stored_bytes(make, path) -> bytes | None:
    """The bytes stored at ``path``, or ``make()``'s, written there; ``None`` where ``make``
    fails, which is remembered next to ``path`` (a later process does not try again)."""
    if os.path.exists(path + ".none"):
        return None
    if os.path.exists(path):
        try:
            with open(path, "rb") as fh:
                blob = fh.read()
            stats["loaded"] += 1
            return blob
        except Exception:  # unreadable: export it again
            pass
    try:
        blob = make()
    except Exception:
        stats["failed"] += 1
        _write(path + ".none", b"")
        return None
    _write(path, blob)
    stats["exported"] += 1
    return blob


def _stored_tangents(lin, primals, tangents):
    """``(outputs, output tangents)`` of a stored kernel from its stored programs: the outputs
    and residuals from ``fwd``, the tangents from the stored JVP as a linear map whose transpose
    is ``bwd`` on those residuals. ``lax.custom_linear_solve`` carries a linear map with a given
    transpose, so reverse mode (``grad``) runs ``bwd`` instead of tracing and transposing the
    kernel's Python function. It needs a square map of one real right-hand side: on the flat
    vector ``(inputs, outputs)``, ``(t, _) -> (0, J t)``, whose transpose is
    ``(_, c) -> (J^T c, 0)``. A complex leaf is its (real, imaginary) parts; its cotangent, in
    jax's convention (the pairing ``Re(sum(x * y))``), is ``(real, -imaginary)``."""
    din, dout, avals, outs = lin["din"], lin["dout"], lin["avals"], lin["outs"]
    ps = list(primals)
    fwd_out = lin["fwd"](*ps)
    out, res = fwd_out[: len(outs)], fwd_out[len(outs) :]
    t_like = [avals[i] for i in din]
    o_like = [outs[i] for i in dout]
    dtype = _real_dtype(t_like[0])
    n_in, n_out = _flat_size(t_like), _flat_size(o_like)

    def solve(_, b):
        t = _unflatten(b[:n_in], t_like, cotangent=False)
        tangent = _flatten(lin["jvp"](*ps, *t), cotangent=False)
        return jax.numpy.concatenate([jax.numpy.zeros(n_in, dtype), tangent])

    def transpose_solve(_, c):
        cts = lin["bwd"](*res, *_unflatten(c[n_in:], o_like, cotangent=True))
        return jax.numpy.concatenate([_flatten(cts, cotangent=True), jax.numpy.zeros(n_out, dtype)])

    t = [jax.numpy.asarray(tangents[i], avals[i].dtype) for i in din]
    b = jax.numpy.concatenate([_flatten(t, cotangent=False), jax.numpy.zeros(n_out, dtype)])
    x = jax.lax.custom_linear_solve(lambda v: v, b, solve, transpose_solve)
    it = iter(_unflatten(x[n_in:], o_like, cotangent=False))
    t_out = [
        next(it) if i in set(dout) else np.zeros(x.shape, jax.dtypes.float0)
        for i, x in enumerate(outs)
    ]
    return list(out), t_out


def _flat_size(like) -> int:
    return sum(math.prod(x.shape) * (2 if _complex(x) else 1) for x in like)


def _complex(x) -> bool:
    return jax.numpy.issubdtype(x.dtype, jax.numpy.complexfloating)


def _flatten(parts, *, cotangent):
    pieces = []
    for x in parts:
        x = jax.numpy.ravel(x)
        if _complex(x):
            pieces += [x.real, -x.imag if cotangent else x.imag]
        else:
            pieces.append(x)
    return jax.numpy.concatenate(pieces)


def _unflatten(v, like, *, cotangent):
    parts, k = [], 0
    for x in like:
        n = math.prod(x.shape)
        if _complex(x):
            re, im = v[k : k + n], v[k + n : k + 2 * n]
            z = re - 1j * im if cotangent else re + 1j * im
            parts.append(z.astype(x.dtype).reshape(x.shape))
            k += 2 * n
        else:
            parts.append(v[k : k + n].reshape(x.shape))
            k += n
    return parts


def _export(fn, leaves, treedef, path):
    flat = _flat_fn(fn, leaves, treedef)
    avals = [
        jax.ShapeDtypeStruct(x.shape, x.dtype, weak_type=_weak(x))
        for x in leaves
        if eqx.is_array(x)
    ]
    exported = jax.export.export(jax.jit(flat))(*avals)
    skeleton_bytes = pickle.dumps(flat.skeleton[0])
    blob = bytes(exported.serialize())
    _write(path, pickle.dumps({"exported": blob, "skeleton": skeleton_bytes}))
    # Run what a later process will read (a deserialized kernel drops the outputs' weak types,
    # which are part of the next kernel's key): this process then asks for the same keys.
    return _runner(jax.export.deserialize(bytearray(blob)), skeleton_bytes, flat, path)


def _weak(x) -> bool:
    return bool(getattr(getattr(x, "aval", None), "weak_type", False))


def exported_jit(fn, name: str | None = None):
    """``eqx.filter_jit(fn)``, whose traced kernel is also stored on disk and reused by later
    processes (see the module docstring). ``fn`` must be traceable as ``eqx.filter_jit`` traces
    it: arrays are traced, everything else is static."""
    jitted = eqx.filter_jit(fn)
    name = name or f"{fn.__module__}.{fn.__qualname__}"

    @functools.wraps(fn)
    def call(*args, **kwargs):
        folder = _enabled_dir()
        if folder is None:
            return jitted(*args, **kwargs)
        leaves, treedef = jax.tree_util.tree_flatten((args, kwargs))
        try:
            key = _key(name, leaves, treedef)
        except Exception:  # an argument this module does not know how to key: run as usual
            key = None
        if key is None:
            stats["bypassed"] += 1
            return jitted(*args, **kwargs)
        arrays = [x for x in leaves if eqx.is_array(x)]
        with _LOCK:
            run = _LOADED.get(key, False)
            if run is False:
                run = _load_or_export(fn, leaves, treedef, os.path.join(folder, key + ".jxp"))
                _LOADED[key] = run
            else:
                stats["reused"] += run is not None
        if run is None:
            return jitted(*args, **kwargs)
        return run(arrays)

    call.jitted = jitted
    call.lower = jitted.lower  # as an eqx.filter_jit function (the traced, not the stored, kernel)
    return call


def _load_or_export(fn, leaves, treedef, path):
    if os.path.exists(path):
        try:
            with open(path, "rb") as fh:
                payload = pickle.load(fh)
            run = _runner(
                jax.export.deserialize(bytearray(payload["exported"])),
                payload["skeleton"],
                _flat_fn(fn, leaves, treedef),
                path,
            )
            stats["loaded"] += 1
            return run
        except Exception:  # unreadable or from an incompatible version: export it again
            pass
    try:
        run = _export(fn, leaves, treedef, path)
        stats["exported"] += 1
        return run
    except Exception:
        # Not exportable (a host callback, an unpicklable static output, ...): run as usual.
        stats["failed"] += 1
        return None
