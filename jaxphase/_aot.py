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
  functions defined at the top level of those packages (and of jax and numpy); or an
  oscillator (`AbstractOscillator`) of any origin: a user's subclass, an `ODEOscillator` of a
  user's function, an .ode file's model, a built-in's bound method. Those are keyed by what
  they compute (`_model_token`): the jaxprs of their vector field (and its JVP), period hint
  and initial state as functions of their parameters, with the values of every constant those
  close over, and the code of a user class's methods with the globals they read. Their array
  leaves (parameters, an .ode file's ``par`` values) are inputs of the program: a new value
  reuses it. A bound method, closure or lambda outside an oscillator is not stored;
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

Nothing read from the store runs code: a file is a fixed binary header, a JSON header and
the bytes ``jax.export`` serialized, with a SHA-256 of its content checked before anything in
it is used; the output's skeleton is JSON whose classes are resolved by name only in packages
already imported from an allow-list; a program naming a host callback is refused. A damaged,
truncated or foreign file (another key's, another format, a planted pickle) is named in one
`StoreWarning` line, ignored and recomputed (docs/files-and-safety.md). Files are written
atomically (`jaxphase._files.atomic_write`). A store that cannot be written (a read-only or
shared cache, a full disk) is read and never written, with one warning line.
``JAXPHASE_EXPORT=0`` (or ``off``) turns this off; it is also off whenever the compilation
cache is off (``JAXPHASE_CACHE_DIR=off``).
"""

from __future__ import annotations

import atexit
import dataclasses
import enum
import functools
import hashlib
import importlib.metadata
import json
import math
import os
import re
import stat
import struct
import sys
import threading
import types
import warnings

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
stats = {"exported": 0, "loaded": 0, "reused": 0, "bypassed": 0, "failed": 0, "damaged": 0}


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
    owner = getattr(x, "__self__", None)
    if owner is not None and not isinstance(owner, types.ModuleType):
        # A bound method (``VanDerPol(mu=3.0).vector_field``): its name says nothing of the
        # values of its object. Inside a model it is keyed by what it computes (`_model_token`).
        return False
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
    """The stored kernel's key, or None where a leaf or node is not of a known kind.

    jaxphase's own models (and every other static argument of a known package) are keyed by
    their static configuration's repr; any other oscillator (a user's subclass, an
    `ODEOscillator` of a user's function, an .ode file's model, a built-in's bound method) by
    what it computes (`_model_token`). Array leaves are inputs of the program: keyed by shape,
    dtype and weak type, never by value."""
    tree = jax.tree_util.tree_unflatten(treedef, leaves)
    outer, outer_def = jax.tree_util.tree_flatten(tree, is_leaf=_is_traced_model)
    if not _safe_tree(outer_def):
        return None
    desc = [name, _environment(), str(outer_def)]
    for x in outer:
        if _is_traced_model(x):
            token = _model_token(x)
            if token is None:
                return None
            desc.append("M" + token)
            arrays = [a for a in jax.tree_util.tree_leaves(x) if eqx.is_array(a)]
        elif eqx.is_array(x):
            arrays = [x]
        elif _safe_leaf(x):
            desc.append("S" + _stable_repr(x))
            continue
        else:
            return None
        for a in arrays:
            where = _placement(a)
            if where is None:
                return None
            desc.append(f"A{tuple(a.shape)}{a.dtype}{'w' if _weak(a) else ''}{where}")
    return hashlib.sha256("\n".join(desc).encode()).hexdigest()


def _placement(a) -> str | None:
    """How an array input is laid out, for the key: ``""`` on one device (or traced), the
    mesh and partition of a `NamedSharding` over several devices (`jaxphase._sharding`'s batch
    and replicated layouts: a sharded map's program is stored too), None for any other
    layout."""
    if isinstance(a, jax.core.Tracer):
        return ""
    sharding = getattr(a, "sharding", None)
    if sharding is None or len(sharding.device_set) <= 1:
        return ""
    if not isinstance(sharding, jax.sharding.NamedSharding):
        return None
    mesh = sharding.mesh
    devices = ",".join(f"{d.platform}:{d.id}" for d in mesh.devices.flat)
    return f"@{dict(mesh.shape)}[{devices}]{sharding.spec}"


def _multi_device(a) -> bool:
    sharding = getattr(a, "sharding", None)
    return sharding is not None and len(sharding.device_set) > 1


# ---------------------------------------------------------------------------------------------
# A model's key from its computation.


def _is_traced_model(x) -> bool:
    """An oscillator that is not entirely jaxphase's own static configuration (a user's class,
    a user's function inside `ODEOscillator`, an .ode file's model, a bound method...)."""
    from ._models.base import AbstractOscillator

    if not isinstance(x, AbstractOscillator):
        return False
    try:
        return not _safe_tree(jax.tree_util.tree_structure(x))
    except Exception:
        return True


#: jaxphase's classes whose static callables are reached only through the methods that
#: `_model_token` traces: ``fn`` through ``vector_field``, an .ode file's ``aux_function``
#: through ``aux`` (traced too).
def _traced_owners() -> tuple[type, ...]:
    from ._models.base import ODEOscillator

    return (ODEOscillator,)


_TOKENS: dict = {}  # (type, treedef, avals) -> token: one trace per model structure and process


def _model_token(m) -> str | None:
    """What ``m`` computes, as a hex SHA-256, or ``None`` where it cannot be told (a vector
    field that does not trace with ``args=None``, an opaque static object, a closed-over
    tracer): the model is then not stored.

    The token holds:

    - the jaxprs, as functions of the model's array leaves (its parameters: inputs of the
      stored program, so their values are not part of the token) and of ``t`` and ``y``, of
      ``vector_field(t, y, None)``, of its JVP in ``y`` and the parameters (a ``custom_jvp``
      rule is inlined there), of ``period_hint`` and ``default_y0`` (read inside kernels), and
      of an .ode model's ``aux``; with the *values* of every constant those jaxprs close over
      (a bound method's model, a closure's arrays, a module global read while tracing);
    - the class and its bases; for each class defined outside jaxphase and the libraries it
      builds on, the code of its methods and properties, their closures and the globals they
      read (`jaxphase._checkpoint.fingerprint`, strict: an object it cannot describe makes the
      model unkeyable), since a kernel may call other methods than the vector field;
    - the static fields (names, source, options) by value, and the array leaves' shapes and
      dtypes.

    Computed once per model structure in a process (a memo keyed by the model's tree
    structure, which holds its static callables by identity): as ``jax.jit``'s own cache, a
    global edited in place inside a running process is not seen until a new function or model
    object is made."""
    leaves, tdef = jax.tree_util.tree_flatten(m)
    avals = tuple(
        (tuple(x.shape), str(x.dtype), _weak(x)) if eqx.is_array(x) else None for x in leaves
    )
    memo = (type(m), tdef, avals)
    try:
        hit = _TOKENS.get(memo)
    except Exception:  # an unhashable static field: no memo
        memo, hit = None, None
    if hit is not None:
        return hit[0]
    try:
        token = _compute_token(m, leaves, tdef, avals)
    except Exception:
        token = None
    if memo is not None:
        _TOKENS[memo] = (token,)
    return token


def _compute_token(m, leaves, tdef, avals) -> str | None:

    h = hashlib.sha256()

    def put(s):
        h.update(s.encode() + b"\0")

    cls = type(m)
    owners = _traced_owners()
    for c in cls.__mro__:
        put(f"class {c.__module__}.{c.__qualname__}")
        if not _safe_module(c.__module__):
            # Methods, properties and class data (not dunders, whose only one a kernel calls
            # is __call__; not dataclass or abc bookkeeping).
            members = {
                k: v
                for k, v in sorted(vars(c).items())
                if (not k.startswith("__") or k == "__call__")
                and k != "_abc_impl"
                and (
                    isinstance(v, (property, staticmethod, classmethod)) or not isinstance(v, type)
                )
            }
            try:
                put("code " + fingerprint(members, strict=True))
            except _Opaque:
                return None
    # Static fields by value; a static callable is covered by the traces below where the class
    # is jaxphase's ODEOscillator (reached only through vector_field / aux), by its code where
    # the class is the user's, and otherwise makes the model unkeyable.
    user_class = not all(_safe_module(c.__module__) for c in cls.__mro__)
    try:
        put("static " + _describe_static(tdef, owners, user_class))
    except _Opaque:
        return None
    put(f"avals {avals}")
    put("traced " + _trace_fingerprint(m, leaves, tdef))
    return h.hexdigest()


def _describe_static(td, owners, user_class) -> str:

    data = td.node_data()
    if data is None:
        return "*"
    kind, aux = data
    covered = isinstance(kind, type) and issubclass(kind, owners)

    def one(a):
        if isinstance(a, tuple | list):
            return "(" + ",".join(one(b) for b in a) + ")"
        if isinstance(a, dict):
            return "{" + ",".join(f"{k!r}:{one(b)}" for k, b in sorted(a.items(), key=str)) + "}"
        if _safe_leaf(a):
            return _stable_repr(a)
        if callable(a) and covered:
            return "<traced>"
        if user_class or not _safe_module(getattr(kind, "__module__", None)):
            return "value:" + fingerprint(a, strict=True)
        raise _Opaque(f"a static {type(a).__qualname__} in {kind.__qualname__}")

    head = f"{getattr(kind, '__module__', '')}.{getattr(kind, '__qualname__', kind)}[{one(aux)}]"
    return (
        head + "(" + ",".join(_describe_static(c, owners, user_class) for c in td.children()) + ")"
    )


def _trace_fingerprint(m, leaves, tdef) -> str:
    """A hash of the jaxprs of ``m``'s vector field (and its JVP), period hint, initial state
    and (an .ode model's) aux outputs, as functions of its array leaves, with the values of
    their constants. Raises where the vector field does not trace."""
    idx = [i for i, x in enumerate(leaves) if eqx.is_array(x)]
    specs = [jax.ShapeDtypeStruct(leaves[i].shape, leaves[i].dtype) for i in idx]
    inexact = [k for k, s in enumerate(specs) if jax.numpy.issubdtype(s.dtype, jax.numpy.inexact)]
    real = jax.dtypes.canonicalize_dtype(float)
    t = jax.ShapeDtypeStruct((), real)
    y = jax.ShapeDtypeStruct((m.n,), real)

    def rebuild(arrays):
        full = list(leaves)
        for i, a in zip(idx, arrays):
            full[i] = a
        return jax.tree_util.tree_unflatten(tdef, full)

    def vf(arrays, t, y):
        return rebuild(arrays).vector_field(t, y, None)

    def vf_jvp(arrays, t, y, dp, dy):
        def f(p, y):
            a = list(arrays)
            for k, v in zip(inexact, p):
                a[k] = v
            return vf(a, t, y)

        return jax.jvp(f, ([arrays[k] for k in inexact], y), (dp, dy))

    h = hashlib.sha256()

    def put_jaxpr(fn, *args):
        closed = jax.make_jaxpr(fn)(*args)
        h.update(str(closed.jaxpr).encode() + b"\0")
        for c in closed.consts:
            a = np.asarray(c)  # a closed-over tracer raises here: not keyable
            if a.dtype.hasobject:
                raise TypeError("an object constant")
            h.update(f"{a.dtype.str}{a.shape}".encode() + np.ascontiguousarray(a).tobytes())

    put_jaxpr(vf, specs, t, y)
    put_jaxpr(vf_jvp, specs, t, y, [specs[k] for k in inexact], y)
    for name in ("period_hint", "default_y0"):
        h.update(name.encode())
        try:
            put_jaxpr(lambda a, name=name: getattr(rebuild(a), name), specs)
        except Exception:  # not traceable (host code): its value, read on the host
            a = np.asarray(getattr(m, name))
            h.update(f"{a.dtype.str}{a.shape}".encode() + np.ascontiguousarray(a).tobytes())
    aux = getattr(m, "aux_function", None)
    if aux is not None:
        put_jaxpr(lambda a, t, y: rebuild(a).aux(t, y), specs, t, y)
    return h.hexdigest()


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


# ---------------------------------------------------------------------------------------------
# Warnings: one line each, once per process and subject.


class StoreWarning(UserWarning):
    """A stored program was damaged or foreign (ignored and recomputed), or the program store
    cannot be written (programs are then read but not stored)."""


_WARNED: set = set()


def _warn(subject: str, message: str) -> None:
    """``message`` as one line (no source line under it), once per ``subject``."""
    if subject in _WARNED:
        return
    _WARNED.add(subject)
    warnings.warn_explicit(message, StoreWarning, filename="jaxphase", lineno=0)


# ---------------------------------------------------------------------------------------------
# The file format: no pickle. A stored file is
#
#     MAGIC (8 bytes) | SHA-256 of the rest (32 bytes) | header length (8 bytes, little endian)
#     | header (UTF-8 JSON) | sections (raw bytes, in the header's order)
#
# The header names the file's key (its own name: a file copied under another key is foreign),
# its kind (kernel, vjp, jvp), the sections' sizes and SHA-256s, and for a kernel the output's
# skeleton as JSON (`_encode_tree`). Sections are the bytes ``jax.export`` serializes. Nothing
# is read as an object: the checksum is checked first, then the JSON, then each section.

MAGIC = b"JPXPRG\x00\x01"
_MAX_BYTES = 1 << 30  # a stored program is 0.1-1 MB; a file past 1 GiB is not one
FORMAT = 1


class _Damaged(Exception):
    """Why a stored file cannot be used (one line)."""


def _pack(key: str, kind: str, meta: dict, sections: list[tuple[str, bytes]]) -> bytes:
    header = {
        "format": FORMAT,
        "key": key,
        "kind": kind,
        "meta": meta,
        "sections": [[n, len(b), hashlib.sha256(b).hexdigest()] for n, b in sections],
    }
    head = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    body = struct.pack("<Q", len(head)) + head + b"".join(b for _, b in sections)
    return MAGIC + hashlib.sha256(body).digest() + body


def _unpack(blob: bytes, key: str, kind: str) -> tuple[dict, dict[str, bytes]]:
    """``(meta, sections)`` of a file `_pack` wrote for ``key`` and ``kind``, else `_Damaged`."""
    if len(blob) < len(MAGIC) + 40 or blob[: len(MAGIC)] != MAGIC:
        raise _Damaged("not a jaxphase program file")
    digest, body = blob[len(MAGIC) : len(MAGIC) + 32], blob[len(MAGIC) + 32 :]
    if hashlib.sha256(body).digest() != digest:
        raise _Damaged("its checksum does not match its content")
    (n,) = struct.unpack("<Q", body[:8])
    try:
        header = json.loads(body[8 : 8 + n].decode())
    except ValueError:
        raise _Damaged("its header is not JSON") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise _Damaged("written by another version of jaxphase")
    if header.get("key") != key or header.get("kind") != kind:
        raise _Damaged(f"holds the {header.get('kind')} of another computation")
    sections, at = {}, 8 + n
    for entry in header.get("sections", []):
        name, size, sha = entry
        part = body[at : at + size]
        if len(part) != size or hashlib.sha256(part).hexdigest() != sha:
            raise _Damaged(f"its section {name!r} is damaged")
        sections[name] = part
        at += size
    if at != len(body):
        raise _Damaged("it has trailing bytes")
    meta = header.get("meta")
    return (meta if isinstance(meta, dict) else {}), sections


def _read(path: str, kind: str) -> tuple[dict, dict[str, bytes]] | None:
    """The stored file at ``path``, checked; ``None`` (with one warning line) if it is missing,
    unreadable, damaged or foreign: the caller then recomputes it (and overwrites it)."""
    key = os.path.basename(path)
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode) or st.st_size > _MAX_BYTES:
            # A FIFO, a device (a link to /dev/zero) or a giant: never read.
            what = "not a regular file" if not stat.S_ISREG(st.st_mode) else "too large"
            _warn(path, f"jaxphase: stored program {path} ignored: {what}; recomputing it")
            stats["damaged"] += 1
            return None
        with open(path, "rb") as fh:
            blob = fh.read(_MAX_BYTES + 1)
    except FileNotFoundError:
        return None
    except OSError as e:
        _warn(path, f"jaxphase: cannot read stored program {path} ({e.strerror}); recomputing it")
        return None
    try:
        return _unpack(blob, key, kind)
    except (_Damaged, ValueError, struct.error) as e:
        why = str(e) if isinstance(e, _Damaged) else "its header is damaged"
        _warn(path, f"jaxphase: stored program {path} ignored: {why}; recomputing it")
        stats["damaged"] += 1
        return None


def _deserialize(path: str, blob: bytes):
    """``jax.export.deserialize``, refusing a program that calls back into Python
    (`_check_calls`)."""
    _check_calls(blob)
    return jax.export.deserialize(bytearray(blob))


#: Custom-call targets by which a compiled program runs Python code of this process (JAX's
#: host callbacks: ``pure_callback``, ``io_callback``, ``debug.callback``), or any name that
#: looks like one.
_CALLBACK = re.compile(rb"[A-Za-z0-9_.]*callback[A-Za-z0-9_.]*", re.IGNORECASE)


def _check_calls(blob: bytes) -> None:
    """A stored program must not call back into Python: ``jax.export`` refuses to export a
    host callback, so a stored file that names one is foreign (crafted, with a valid checksum).
    The serialized program keeps its strings as bytes (MLIR bytecode's string table), so a scan
    of the bytes finds such a target without parsing the program (printing it as text costs
    0.5 s for the shooting kernel). A false alarm (a function of the user's named
    ``*callback*``) only costs a recomputation."""
    found = _CALLBACK.search(blob)
    if found:
        name = found.group().decode(errors="replace")[:60]
        raise _Damaged(f"it calls {name!r}: a stored program never calls back into Python")


def _write(path: str, payload: bytes) -> bool:
    """Store ``payload`` at ``path`` atomically; ``False`` (one warning line, and no further
    writes in this process) where the store cannot be written."""
    folder = os.path.dirname(path)
    if _read_only(folder):
        return False
    from ._files import atomic_write

    try:
        with atomic_write(path, "wb") as fh:
            fh.write(payload)
        return True
    except OSError as e:
        _READ_ONLY[folder] = True
        cause = getattr(e.__cause__, "strerror", None) or e.strerror or str(e)
        _warn(
            "write:" + folder,
            f"jaxphase: cannot write to the program store {folder} ({cause}); "
            "stored programs are read, new ones are not stored",
        )
        return False


_READ_ONLY: dict[str, bool] = {}


def _read_only(folder: str) -> bool:
    """Whether the program store ``folder`` must not be written: the cache is read-only
    (`jaxphase._config`), or ``folder`` (or the first existing folder above it) has no write
    permission, also for root (a folder made read-only on purpose, or shared, is never
    written)."""
    if folder not in _READ_ONLY:
        from . import _config

        probe = folder
        while not os.path.isdir(probe) and os.path.dirname(probe) != probe:
            probe = os.path.dirname(probe)
        ro = bool(getattr(_config, "_READ_ONLY", False)) or not _config.writable(probe)
        _READ_ONLY[folder] = ro
        if ro and not getattr(_config, "_READ_ONLY", False):
            _warn(
                "write:" + folder,
                f"jaxphase: the program store {folder} is read-only; stored programs are "
                "read, new ones are not stored",
            )
    return _READ_ONLY[folder]


# ---------------------------------------------------------------------------------------------
# The output's skeleton as JSON: pytree nodes by module and qualified name (resolved only in
# allow-listed packages already imported, never imported because a file says so), static values
# as tagged JSON scalars.


class _Unstorable(Exception):
    pass


def _ref(obj) -> list[str]:
    mod, qual = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
    if not (isinstance(mod, str) and isinstance(qual, str)) or "<" in qual:
        raise _Unstorable(f"{obj!r} has no importable name")
    if not _safe_module(mod) or _resolve([mod, qual]) is not obj:
        raise _Unstorable(f"{obj!r} is not a known package's")
    return [mod, qual]


def _resolve(ref):
    mod, qual = ref
    if not (isinstance(mod, str) and isinstance(qual, str)) or not _safe_module(mod):
        raise _Damaged(f"names {mod}.{qual}, not of a known package")
    obj = sys.modules.get(mod)
    if obj is None:
        raise _Damaged(f"names a module not imported: {mod}")
    for part in qual.split("."):
        if part.startswith("__") or "<" in part:
            raise _Damaged(f"names {mod}.{qual}")
        obj = getattr(obj, part)
    return obj


def _enc(x):
    if x is None:
        return ["n"]
    if isinstance(x, enum.Enum):
        return ["e", _ref(type(x)), _enc(x.value)]
    if isinstance(x, bool):
        return ["b", x]
    if isinstance(x, int):
        return ["i", str(x)]
    if isinstance(x, float):
        return ["f", float.hex(x)]
    if isinstance(x, complex):
        return ["c", float.hex(x.real), float.hex(x.imag)]
    if isinstance(x, str):
        return ["s", x]
    if isinstance(x, bytes):
        return ["y", x.hex()]
    if isinstance(x, np.dtype):
        return ["dt", x.str]
    if isinstance(x, np.generic):
        return ["g", x.dtype.str, x.tobytes().hex()]
    if isinstance(x, tuple):
        return ["t", [_enc(v) for v in x]]
    if isinstance(x, list):
        return ["l", [_enc(v) for v in x]]
    if isinstance(x, dict):
        return ["d", [[_enc(k), _enc(v)] for k, v in x.items()]]
    if isinstance(x, type) or isinstance(x, types.FunctionType):
        return ["k", _ref(x)]
    # A sentinel of a known package (equinox's MISSING): found by identity in its module.
    mod = sys.modules.get(getattr(type(x), "__module__", ""))
    if mod is not None and _safe_module(mod.__name__):
        for name, v in vars(mod).items():
            if v is x and not name.startswith("__"):
                return ["o", [mod.__name__, name]]
    raise _Unstorable(f"cannot store a static output of type {type(x).__qualname__}")


def _dec(v):
    tag = v[0]
    if tag == "n":
        return None
    if tag == "e":
        cls = _resolve(v[1])
        if not (isinstance(cls, type) and issubclass(cls, enum.Enum)):
            raise _Damaged("names an enum that is not one")
        return cls(_dec(v[2]))
    if tag == "b":
        return bool(v[1])
    if tag == "i":
        return int(v[1])
    if tag == "f":
        return float.fromhex(v[1])
    if tag == "c":
        return complex(float.fromhex(v[1]), float.fromhex(v[2]))
    if tag == "s":
        return str(v[1])
    if tag == "y":
        return bytes.fromhex(v[1])
    if tag == "dt":
        return np.dtype(v[1])
    if tag == "g":
        dt = np.dtype(v[1])
        if dt.hasobject:
            raise _Damaged("holds an object scalar")
        return np.frombuffer(bytes.fromhex(v[2]), dt)[0]
    if tag == "t":
        return tuple(_dec(a) for a in v[1])
    if tag == "l":
        return [_dec(a) for a in v[1]]
    if tag == "d":
        return {_dec(k): _dec(a) for k, a in v[1]}
    if tag == "k":
        obj = _resolve(v[1])
        if not (isinstance(obj, type) or isinstance(obj, types.FunctionType)):
            raise _Damaged("names something that is neither a class nor a function")
        return obj
    if tag == "o":
        return _resolve(v[1])
    raise _Damaged(f"has an unknown tag {tag!r}")


_BUILTIN_NODES = {"tuple": tuple, "list": list, "dict": dict, "None": type(None)}


def _encode_tree(td) -> object:
    data = td.node_data()
    if data is None:
        return "*"
    kind, aux = data
    name = next((k for k, v in _BUILTIN_NODES.items() if v is kind), None)
    return {
        "node": name if name is not None else _ref(kind),
        "aux": _enc(aux),
        "children": [_encode_tree(c) for c in td.children()],
    }


def _decode_tree(obj):
    from jax._src.tree_util import default_registry

    if obj == "*":
        return jax.tree_util.tree_structure(0)
    if not isinstance(obj, dict):
        raise _Damaged("its skeleton is damaged")
    node = obj["node"]
    kind = _BUILTIN_NODES[node] if isinstance(node, str) else _resolve(node)
    if not isinstance(kind, type):
        raise _Damaged("its skeleton names a node that is not a class")
    children = [_decode_tree(c) for c in obj["children"]]
    return jax.tree_util.PyTreeDef.from_node_data_and_children(
        default_registry, (kind, _dec(obj["aux"])), children
    )


def _encode_skeleton(skeleton) -> dict:
    """The output skeleton (arrays as `_Slot`) as JSON; `_Unstorable` where a node or static
    value has no safe description, or the description does not read back equal."""
    leaves, td = jax.tree_util.tree_flatten(skeleton)
    enc = {
        "tree": _encode_tree(td),
        "leaves": ["A" if isinstance(x, _Slot) else _enc(x) for x in leaves],
    }
    try:
        back_leaves, back_td = _decode_skeleton(json.loads(json.dumps(enc)))
    except _Damaged as e:
        raise _Unstorable(str(e)) from None
    same = back_td == td and all(
        isinstance(a, _Slot) if isinstance(b, _Slot) else (type(a) is type(b) and a == b)
        for b, a in zip(leaves, back_leaves)
    )
    if not same:
        raise _Unstorable("the output's structure does not read back equal")
    return enc


def _decode_skeleton(enc: dict):
    try:
        td = _decode_tree(enc["tree"])
        leaves = [_Slot() if v == "A" else _dec(v) for v in enc["leaves"]]
    except _Damaged:
        raise
    except Exception as e:
        raise _Damaged(f"its skeleton does not read back ({type(e).__name__})") from None
    if td.num_leaves != len(leaves):
        raise _Damaged("its skeleton is damaged")
    return leaves, td


def _uncommitted(x):
    """``x`` as a plain jit output would be: not committed to its device. A deserialized
    kernel's outputs are committed to the device it ran on, and a committed array cannot meet a
    batch sharded over several devices in one call (``asymptotic_phase(..., devices="all")``
    with the cycle of `find_limit_cycle`). Same buffers, no copy; through a private constructor
    of jax (a host copy if that ever moves; tests/test_aot.py checks it)."""
    if not getattr(x, "_committed", False) or _multi_device(x):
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


def _spread(arrays, place, nr_devices):
    """The call's arrays for a program that spans ``nr_devices`` devices: as they are, unless
    none is laid out over several devices, then replicated on ``place``'s (the `Placement` among
    the program's static arguments). A program whose inputs sit on one device but which
    computes over a mesh inside (`run_engine_from_key`'s ``shard_map``) is otherwise called in a
    one-device context, which jax.export refuses (`jaxphase return-times` on two devices)."""
    if nr_devices <= 1 or place is None or any(_multi_device(x) for x in arrays):
        return arrays
    if getattr(place, "num_devices", 0) != nr_devices:
        return arrays
    return [jax.device_put(x, place.replicated) for x in arrays]


def _placement_of(leaves):
    """The `jaxphase._sharding.Placement` among a call's static leaves, or None."""
    from ._sharding import Placement

    return next((x for x in leaves if isinstance(x, Placement)), None)


def _runner(exported, skeleton, flat, path=None, compiler_options=None, place=None):
    """``run(arrays)``: the stored kernel on concrete arrays (one compiled call), or, on tracers,
    a call that a surrounding ``jit`` lowers to the stored program. Under ``vmap`` it is ``fn``
    itself that is batched (``flat``: the stored program has no batching rule). A derivative
    of first order uses two more stored programs, the kernel's JVP and VJP (`_derivatives`,
    next to ``path``); higher orders differentiate ``fn`` itself."""
    sk_leaves, sk_def = skeleton  # (`_decode_skeleton`)
    # (compiler_options: `exported_jit`'s quick; the XLA cache's key includes them.)
    eager = jax.jit(exported.call, compiler_options=compiler_options)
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
            arrays = _spread(arrays, place, exported.nr_devices)
            out = iter(_uncommitted(x) for x in eager(*arrays))
        return jax.tree_util.tree_unflatten(
            sk_def, [next(out) if isinstance(x, _Slot) else x for x in sk_leaves]
        )

    # XLA's compilation of the program for arrays like these, ahead of its first call (written
    # to the compilation cache, where the call finds it).
    run.precompile = lambda arrays: eager.lower(
        *_spread(arrays, place, exported.nr_devices)
    ).compile()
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
        return [("fwd", bytes(fwd.serialize())), ("bwd", bytes(bwd.serialize()))]

    def export_jvp():
        exp = jax.export.export(jax.jit(jvp_flat))(*avals, *[avals[i] for i in din])
        return [("exported", bytes(exp.serialize()))]

    # The set of differentiated inputs is part of the programs' names.
    stem = path[:-4] + "." + hashlib.sha256(repr(tuple(din)).encode()).hexdigest()[:12]
    pair = _stored(export_pair, f"{stem}.vjp.jxp", "vjp", ("fwd", "bwd"))
    if pair is None:
        return None
    fwd, bwd = pair["fwd"], pair["bwd"]
    jvp = _stored(export_jvp, f"{stem}.jvp.jxp", "jvp", ("exported",))
    if jvp is None:
        # A kernel with a custom_vjp inside (diffrax's checkpointed adjoint) has no forward
        # mode at all, and reverse mode never runs the forward map (it is only transposed):
        # a stand-in that fails loudly if anything ever runs it.
        jvp_flat = functools.partial(_no_forward, [outs[i] for i in dout])
        jvp = types.SimpleNamespace(call=jvp_flat)
    else:
        jvp = jvp["exported"]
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


def _stored(make, path, kind, names):
    """The programs stored at ``path`` (``{name: Exported}`` for ``names``), or ``make()``'s
    (``[(name, serialized bytes)]``), written there; ``None`` where ``make`` fails, which is
    remembered next to ``path`` (a later process does not try again), or where the store cannot
    be written and there is nothing stored (then nothing is gained over the plain function)."""
    if os.path.exists(path + ".none"):
        return None
    found = _read(path, kind)
    if found is not None:
        try:
            out = {n: _deserialize(path, found[1][n]) for n in names}
            stats["loaded"] += 1
            return out
        except Exception as e:  # foreign programs with a valid checksum, a jax that moved
            why = str(e) if isinstance(e, _Damaged) else f"{type(e).__name__} on reading it"
            _warn(path, f"jaxphase: stored program {path} ignored: {why}; recomputing it")
            stats["damaged"] += 1
    if _read_only(os.path.dirname(path)):
        return None
    try:
        sections = make()
    except Exception:
        stats["failed"] += 1
        _write(path + ".none", b"")
        return None
    _write(path, _pack(os.path.basename(path), kind, {}, sections))
    stats["exported"] += 1
    return {n: jax.export.deserialize(bytearray(b)) for n, b in sections}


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
    # An input laid out over several devices keeps its sharding in the program (a sharded
    # map's kernel); one on a single device stays unspecified, as before.
    avals = [
        jax.ShapeDtypeStruct(
            x.shape, x.dtype, weak_type=_weak(x), sharding=x.sharding if _multi_device(x) else None
        )
        for x in leaves
        if eqx.is_array(x)
    ]
    exported = jax.export.export(jax.jit(flat))(*avals)
    skeleton = _encode_skeleton(flat.skeleton[0])
    blob = bytes(exported.serialize())
    _write(
        path, _pack(os.path.basename(path), "kernel", {"skeleton": skeleton}, [("exported", blob)])
    )
    # Run what a later process will read (a deserialized kernel drops the outputs' weak types,
    # which are part of the next kernel's key): this process then asks for the same keys.
    return _runner(
        jax.export.deserialize(bytearray(blob)),
        _decode_skeleton(skeleton),
        flat,
        path,
        _compiler_options(fn, leaves, treedef),
        _placement_of(leaves),
    )


def _weak(x) -> bool:
    return bool(getattr(getattr(x, "aval", None), "weak_type", False))


#: XLA's options for a program that runs briefly once compiled (`exported_jit`'s ``quick``):
#: LLVM's optimisation passes off. Measured in fresh processes on the 2-core machine, cold:
#: Van der Pol's first guess compiled in 1.5 s instead of 3.7 s and its shooting in 2.2 s
#: instead of 5.2 s, with periods equal to 12 digits and runs 0-15 % longer (a cycle runs for
#: milliseconds to seconds). Vectorised arithmetic needs LLVM's passes: the 200 x 200 phase
#: map's kernel ran 2.5 times longer, a 256-phase DirectPRC 3 times (0.14 -> 0.43 s) and an
#: AutodiffPRC 2.7 times, so those keep XLA's default.
QUICK_COMPILE = {"xla_backend_optimization_level": 0}

#: For each stored program that may compile quickly (by its function): ``True``, or a rule of
#: the call's arguments saying whether this program does (`_compiler_options`).
_COMPILER_OPTIONS: dict = {}

#: The most states of a model whose cycle programs compile quickly (`small_model`): measured on
#: models of 2 to 4 states (Van der Pol, Morris-Lecar, Hodgkin-Huxley, XPPAUT's periodic
#: files). A larger network's n x n variational matrix is vectorised arithmetic, which needs
#: LLVM's passes, so it keeps XLA's default.
QUICK_MAX_STATES = 8


def small_model(model, *args, **kwargs) -> bool:
    """An ``exported_jit`` ``quick`` rule: the first argument is a model of at most
    `QUICK_MAX_STATES` states."""
    return int(getattr(model, "n", QUICK_MAX_STATES + 1)) <= QUICK_MAX_STATES


def _compiler_options(fn, leaves, treedef):
    """XLA's options for the stored program of ``fn`` at these arguments: `QUICK_COMPILE` where
    its ``quick`` says so, else None (XLA's default). A rule must read only what the program's
    key reads (static values, array shapes and dtypes): one key, one set of options."""
    rule = _COMPILER_OPTIONS.get(fn)
    if rule is None:
        return None
    if rule is True:
        return QUICK_COMPILE
    args, kwargs = jax.tree_util.tree_unflatten(treedef, leaves)
    return QUICK_COMPILE if rule(*args, **kwargs) else None


def exported_jit(fn=None, name: str | None = None, *, quick=False):
    """``eqx.filter_jit(fn)``, whose traced kernel is also stored on disk and reused by later
    processes (see the module docstring). ``fn`` must be traceable as ``eqx.filter_jit`` traces
    it: arrays are traced, everything else is static.

    ``quick=True``: the stored program is compiled with `QUICK_COMPILE` (a cycle's shooting:
    compiled in every cold process, run briefly); a function of the call's arguments: where it
    returns True (a PRC by the adjoint method of a small model, not a vectorised one). A
    decorator too: ``@exported_jit(quick=True)``."""
    if fn is None:
        return lambda f: exported_jit(f, name, quick=quick)
    if quick is not False:
        _COMPILER_OPTIONS[fn] = quick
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
        run = _obtain(fn, leaves, treedef, os.path.join(folder, key + ".jxp"), key)
        if run is None:
            return jitted(*args, **kwargs)
        return run(arrays)

    def prefetch(*args, **kwargs):
        """Read or trace and store this program for arguments of the shapes and dtypes of
        ``args`` (their values are not used and nothing is run), and compile it, in a
        background thread: a later call with such arguments finds it ready. Returns the
        thread, or None where there is nothing to do (no store, already in this process)."""
        folder = _enabled_dir()
        if folder is None:
            return None
        leaves, treedef = jax.tree_util.tree_flatten((args, kwargs))
        try:
            key = _key(name, leaves, treedef)
        except Exception:
            return None
        if key is None or key in _LOADED:
            return None
        path = os.path.join(folder, key + ".jxp")

        def work():
            try:
                _obtain(fn, leaves, treedef, path, key, [x for x in leaves if eqx.is_array(x)])
            except Exception:  # only a head start: the call itself does it again and says why
                pass

        thread = threading.Thread(target=work, name=f"jaxphase-prefetch-{name}", daemon=True)
        thread.start()
        _PREFETCHES.append(thread)
        return thread

    call.jitted = jitted
    call.prefetch = prefetch
    call.lower = jitted.lower  # as an eqx.filter_jit function (the traced, not the stored, kernel)
    return call


#: Prefetch threads, joined at exit: a process that ends while one is inside XLA's compiler
#: (its guess said NO_OSCILLATION, say) waits for it rather than tear the runtime down under it.
_PREFETCHES: list[threading.Thread] = []


@atexit.register
def _join_prefetches() -> None:
    for thread in _PREFETCHES:
        thread.join()


class _Pending:
    """A program being read or traced by another thread (`_obtain`)."""

    def __init__(self):
        self.done = threading.Event()


def _obtain(fn, leaves, treedef, path, key, compile_for=None):
    """The runner of the stored program ``key`` (or None: not storable): from this process's
    memo, else read or traced and stored (`_load_or_export`) and, given ``compile_for``
    (arrays like the call's), compiled. One thread does that per key; another that asks for
    the same key meanwhile waits for it (rather than compile the same program beside it), and
    other keys go on (a `prefetch` traces the next program while this thread compiles or runs
    its own)."""
    with _LOCK:
        run = _LOADED.get(key, False)
        if run is False:
            mine = _Pending()
            _LOADED[key] = mine
        elif isinstance(run, _Pending):
            mine = None
        else:
            stats["reused"] += run is not None
            return run
    if mine is None:  # another thread is on it
        run.done.wait()
        return _obtain(fn, leaves, treedef, path, key, compile_for)
    run = None
    try:
        run = _load_or_export(fn, leaves, treedef, path)
        if run is not None and compile_for is not None:
            run.precompile(compile_for)
    finally:
        with _LOCK:
            _LOADED[key] = run
        mine.done.set()
    return run


#: What a stored program computes, for the line `_announce` writes (by the function's name).
_WHAT = {
    "_initial_guess": "the first guess of the cycle",
    "_shoot": "the cycle's shooting",
    "_newton": "the cycle's Newton solve",
    "_shoot_newton_impl": "the cycle's samples and PRC",
    "_phase_response": "the PRC",
    "_advance": "the asymptotic-phase kernel",
    "_classify_rest": "the equilibrium test",
}


def _announce(fn, leaves, treedef) -> None:
    """One line on a terminal's stderr when a program is traced and compiled for the first
    time (nothing is stored for it yet): a first call can take 10 s and more, and said nothing.
    Only on a terminal and only where `jaxphase._config.announce_compiles` (the command line
    says what it does in its own words and turns this off); never raises."""
    import sys

    from . import _config

    try:
        if not (_config.announce_compiles and sys.stderr.isatty()):
            return
        name = getattr(fn, "__name__", "")
        what = _WHAT.get(name)
        if what is None:
            return
        model = next(
            (
                x
                for x in jax.tree_util.tree_leaves(
                    jax.tree_util.tree_unflatten(treedef, leaves), is_leaf=_is_model
                )
                if _is_model(x)
            ),
            None,
        )
        of = f" of {_model_name(model)}" if model is not None else ""
        print(
            f"jaxphase: compiling {what}{of} (first run only; stored for the next)",
            file=sys.stderr,
            flush=True,
        )
    except Exception:  # a message only
        pass


def _is_model(x) -> bool:
    from ._models.base import AbstractOscillator

    return isinstance(x, AbstractOscillator)


def _model_name(model) -> str:
    """The .ode file's name, the function's of an `ODEOscillator`, else the class name."""
    source = getattr(model, "source", None)
    if isinstance(source, str) and source != "<string>":
        return os.path.basename(source)
    fn = getattr(model, "fn", None)
    name = getattr(fn, "__name__", "<lambda>") if fn is not None else "<lambda>"
    return name if name != "<lambda>" else type(model).__name__


def _load_or_export(fn, leaves, treedef, path):
    found = _read(path, "kernel")
    if found is not None:
        meta, sections = found
        try:
            run = _runner(
                _deserialize(path, sections["exported"]),
                _decode_skeleton(meta["skeleton"]),
                _flat_fn(fn, leaves, treedef),
                path,
                _compiler_options(fn, leaves, treedef),
                _placement_of(leaves),
            )
            stats["loaded"] += 1
            return run
        except Exception as e:  # foreign content with a valid checksum, a jax that moved
            why = str(e) if isinstance(e, _Damaged) else f"{type(e).__name__} on reading it"
            _warn(path, f"jaxphase: stored program {path} ignored: {why}; recomputing it")
            stats["damaged"] += 1
    if _read_only(os.path.dirname(path)):
        # Nothing to read and nothing may be written: the plain jit (tracing to export, then
        # not storing, would cost more than it).
        return None
    _announce(fn, leaves, treedef)
    try:
        run = _export(fn, leaves, treedef, path)
        stats["exported"] += 1
        return run
    except Exception:
        # Not exportable (a host callback, a static output with no safe description, ...):
        # run as usual.
        stats["failed"] += 1
        return None


# ---------------------------------------------------------------------------------------------
# Fingerprints of values, for checkpoints (jaxphase._checkpoint) and user classes' code (not reprs: an equinox module prints its parameters as ``f64[]``).


class _Opaque(Exception):
    """An object a strict fingerprint cannot describe by value (its repr names a memory
    address and it is no dataclass, function, array or container)."""


class _Ctx:
    def __init__(self, strict: bool):
        self.strict = strict
        self.seen: set[int] = set()


def _feed(h, x, depth: int = 0, ctx: _Ctx | None = None) -> None:
    ctx = ctx or _Ctx(False)
    if depth > 60:  # self-referencing objects: stop rather than recurse forever
        if ctx.strict:
            raise _Opaque("nested too deep")
        h.update(b"<deep>")
        return
    d = depth + 1
    if x is None or isinstance(x, (bool, int, float, complex, str, bytes)):
        h.update(f"{type(x).__name__}:{x!r};".encode())
    elif isinstance(x, types.ModuleType):
        h.update(f"module:{x.__name__};".encode())
    elif isinstance(x, (np.ndarray, np.generic)) or hasattr(x, "__array__"):
        try:
            a = np.asarray(x)
        except Exception:  # e.g. a tracer: fall back to its type
            if ctx.strict:
                raise _Opaque(f"an array that has no value here ({type(x).__name__})") from None
            h.update(f"<{type(x).__name__}>".encode())
            return
        if a.dtype == object:
            h.update(b"objarray:")
            for v in a.ravel():
                _feed(h, v, d, ctx)
            return
        h.update(f"array:{a.dtype.str}:{a.shape};".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    elif isinstance(x, (list, tuple, set, frozenset)):
        items = sorted(x, key=repr) if isinstance(x, (set, frozenset)) else x
        h.update(f"{type(x).__name__}[{len(x)}]:".encode())
        for v in items:
            _feed(h, v, d, ctx)
    elif isinstance(x, dict):
        h.update(f"dict[{len(x)}]:".encode())
        for k in sorted(x, key=str):
            _feed(h, str(k), d, ctx)
            _feed(h, x[k], d, ctx)
    elif dataclasses.is_dataclass(x) and not isinstance(x, type):  # equinox modules too
        h.update(f"{type(x).__module__}.{type(x).__qualname__}(".encode())
        for f in dataclasses.fields(x):
            h.update(f"{f.name}=".encode())
            _feed(h, getattr(x, f.name, None), d, ctx)
        h.update(b")")
        _feed_computation(h, x)
    elif isinstance(x, functools.partial):
        h.update(b"partial:")
        _feed(h, (x.func, x.args, x.keywords), d, ctx)
    elif isinstance(x, types.MethodType):
        h.update(b"method:")
        _feed(h, x.__func__, d, ctx)
        _feed(h, x.__self__, d, ctx)
    elif isinstance(x, (property, staticmethod, classmethod)):
        h.update(f"{type(x).__name__}:".encode())
        for f in (x.fget, x.fset, x.fdel) if isinstance(x, property) else (x.__func__,):
            _feed(h, f, d, ctx)
    elif isinstance(x, types.FunctionType):
        h.update(f"function:{x.__module__}.{x.__qualname__};".encode())
        if _library(x.__module__) and "<" not in x.__qualname__:
            return  # a library's top-level function: its name and the versions (fingerprint)
        if id(x) in ctx.seen:  # recursion between functions: once is enough
            return
        ctx.seen.add(id(x))
        _feed_code(h, x.__code__, d, ctx)
        _feed(h, x.__defaults__, d, ctx)
        _feed(h, x.__kwdefaults__, d, ctx)
        _feed(h, [c.cell_contents for c in (x.__closure__ or ()) if _has_contents(c)], d, ctx)
        _feed_globals(h, x, d, ctx)
    elif isinstance(x, type):
        h.update(f"type:{x.__module__}.{x.__qualname__};".encode())
        if not _library(x.__module__) and id(x) not in ctx.seen:
            # A user's class: what it defines (an edited method is another class).
            ctx.seen.add(id(x))
            for k, v in sorted(vars(x).items()):
                if isinstance(v, (types.FunctionType, property, staticmethod, classmethod)):
                    h.update(f"{k}=".encode())
                    _feed(h, v, d, ctx)
    elif callable(x) and hasattr(x, "__wrapped__"):  # jax.jit, functools.wraps, ...
        h.update(f"wrapped:{type(x).__qualname__}:".encode())
        _feed(h, x.__wrapped__, d, ctx)
    else:
        r = repr(x)
        # Default reprs carry a memory address, different in every process: use the type only.
        h.update(f"{type(x).__module__}.{type(x).__qualname__}:".encode())
        if " at 0x" not in r:
            h.update(r.encode())
        else:  # at least the name of a callable
            named = _library(getattr(x, "__module__", None) or type(x).__module__)
            if ctx.strict and not named:
                raise _Opaque(f"an object of type {type(x).__qualname__}")
            name = f"{getattr(x, '__module__', '')}.{getattr(x, '__qualname__', '')}"
            h.update(name.encode())


def _library(module: str | None) -> bool:
    """Whether ``module`` belongs to jaxphase, the libraries it builds on, or Python's
    standard library: its functions are told by name (and the versions in every
    fingerprint)."""
    if not isinstance(module, str):
        return False

    top = module.split(".")[0]
    return top in _SAFE_PACKAGES or top in sys.stdlib_module_names or top in _PACKAGES


#: Other installed libraries whose functions a model may call (told by name and version).
_PACKAGES = ("scipy", "jaxtyping", "interpax", "quadax")


def _has_contents(cell) -> bool:
    try:
        _ = cell.cell_contents
    except ValueError:  # an empty cell (a name not bound yet)
        return False
    return True


def _code_names(code) -> set[str]:
    names = set(code.co_names)
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            names |= _code_names(c)
    return names


def _feed_code(h, code, depth, ctx=None) -> None:
    h.update(code.co_code)
    h.update(repr(code.co_names).encode())
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            _feed_code(h, c, depth + 1, ctx)
        else:
            _feed(h, c, depth + 1, ctx)


def _feed_globals(h, fn, depth, ctx) -> None:
    """The values of the module globals ``fn``'s code names: a constant (``SHEAR = 3.0``), a
    helper function, a class, and of a user's module the attributes the code names
    (``params.SHEAR``). A library module is told by its name."""
    names = sorted(_code_names(fn.__code__))
    g = fn.__globals__
    for name in names:
        if name not in g:
            continue
        v = g[name]
        h.update(f"global:{name}=".encode())
        if isinstance(v, types.ModuleType):
            h.update(f"module:{v.__name__};".encode())
            if not _library(v.__name__):
                for attr in names:
                    if attr in vars(v) and not isinstance(vars(v)[attr], types.ModuleType):
                        h.update(f"{v.__name__}.{attr}=".encode())
                        _feed(h, vars(v)[attr], depth + 1, ctx)
        else:
            _feed(h, v, depth + 1, ctx)


def _feed_computation(h, x) -> None:
    """For an oscillator that is not only jaxphase's own configuration: what it computes (the
    traced vector field with its constants: `jaxphase._aot._model_token`), which sees what
    code and values alone can miss (a global of another module, a C function)."""

    try:
        if not _is_traced_model(x):
            return
    except Exception:
        return
    token = _model_token(x)
    h.update(f"computes:{token or 'untraceable'};".encode())


def fingerprint(*objs, strict: bool = False) -> str:
    """A hex SHA-256 of the *values* in ``objs``: arrays by dtype, shape and bytes, equinox
    modules and dataclasses by type and fields, functions by name, byte code, constants,
    closure and the module globals they read, a user's class by the code it defines, an
    oscillator that is not jaxphase's own also by its traced vector field
    (`jaxphase._aot._model_token`); with the versions of jaxphase (its source), jax and the
    libraries, and the platform. Equal values give equal fingerprints in every process.

    With ``strict``, an object that can only be told by its type (its repr names a memory
    address) raises `_Opaque` instead of being fed by its type's name.

    Example:
        >>> fingerprint(jp.StuartLandau(2.0, 1.0)) != fingerprint(jp.StuartLandau(1.0, 0.0))
        True
    """

    h = hashlib.sha256()
    h.update(_environment().encode())
    ctx = _Ctx(strict)
    for o in objs:
        _feed(h, o, 0, ctx)
    return h.hexdigest()
