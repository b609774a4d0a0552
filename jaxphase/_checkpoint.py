"""Chunked, resumable sweeps over many points, with checkpoints that cannot lie.

`run_chunks` splits ``total`` points into chunks of ``chunk_size``, computes each with a caller's
function ``compute(start, stop) -> (phase, status)`` and, with a ``checkpoint_dir``, writes every
finished chunk at once (atomically, `jaxphase._files`). Each chunk file carries its own
fingerprint: the sweep's key (a hash of the model's and cycle's actual parameter *values*, the
grid and the settings, `fingerprint`), the chunk index, start, stop, chunk size and total, and a
SHA-256 of its arrays. On resume a chunk file is loaded only if all of that matches and its
phases are in [0, 2 pi) (or NaN) with known `PhaseStatus` codes; any other file is named in a
one-line `CheckpointWarning` and recomputed. A folder holding another sweep, or this sweep in
chunks of another size, is refused with a `ValueError` before anything in it is rewritten.

Used by `isochron_map`, `hybrid_phase_map` and `smooth_phase_map`.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import sys
import time
import types
import warnings
from collections.abc import Callable

import numpy as np

from ._files import save_npz, write_json
from ._status import PhaseStatus

TWO_PI = 2 * np.pi
FORMAT = 2  # version of the chunk/manifest layout (1: the unchecked chunks before issue 12)


class CheckpointWarning(UserWarning):
    """A checkpoint file was damaged or belongs to another sweep: it is recomputed."""


# ---------------------------------------------------------------------------------------------
# Fingerprints of values (not reprs: an equinox module prints its parameters as ``f64[]``).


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
    from ._aot import _SAFE_PACKAGES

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
    from ._aot import _is_traced_model, _model_token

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
    from ._aot import _environment

    h = hashlib.sha256()
    h.update(_environment().encode())
    ctx = _Ctx(strict)
    for o in objs:
        _feed(h, o, 0, ctx)
    return h.hexdigest()


# ---------------------------------------------------------------------------------------------
# Validation of phase/status arrays (shared with PhaseMap.load).


def known_status_codes(enum=PhaseStatus) -> np.ndarray:
    """The values of ``enum``'s members, read now (new codes are accepted as they appear)."""
    return np.array(sorted(int(m) for m in enum))


def check_phase_status(phase, status, enum=PhaseStatus) -> str | None:
    """Why ``(phase, status)`` cannot be a result, or ``None`` if it can: phases in [0, 2 pi)
    or NaN, codes of ``enum`` (default `PhaseStatus`), and a finite phase wherever the status
    is 0 (CONVERGED / OK)."""
    phase, status = np.asarray(phase), np.asarray(status)
    if not np.issubdtype(phase.dtype, np.floating):
        return f"phase has dtype {phase.dtype}, expected floating point"
    if not np.issubdtype(status.dtype, np.integer):
        return f"status has dtype {status.dtype}, expected integers"
    fin = np.isfinite(phase)
    bad = fin & ~((phase >= 0) & (phase < TWO_PI))
    if np.isinf(phase).any() or bad.any():
        v = phase[np.isinf(phase) | bad][0]
        return f"{int(np.sum(np.isinf(phase) | bad))} phase(s) outside [0, 2 pi), e.g. {v:g}"
    known = known_status_codes(enum)
    unknown = ~np.isin(status, known)
    if unknown.any():
        codes = sorted(set(status[unknown].tolist()))[:5]
        return f"unknown status code(s) {codes} ({enum.__name__} has {known.tolist()})"
    if np.any((status == 0) & ~fin):
        return "a point of status 0 (converged) has a NaN phase"
    return None


def unreadable_reason(e: BaseException) -> str:
    """A short, one-line reason for a failed ``np.load``."""
    import zipfile

    text = str(e)
    if isinstance(e, zipfile.BadZipFile):
        return "truncated or damaged .npz"
    if isinstance(e, EOFError):
        return "empty or truncated file"
    if isinstance(e, ValueError) and "pickle" in text:
        return "not an .npz of plain arrays: garbage or pickled objects"
    first = (text.strip().splitlines() or [""])[0]
    return f"{type(e).__name__}: {first[:120]}"


def _checksum(phase: np.ndarray, status: np.ndarray) -> str:
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(phase, dtype="<f8").tobytes())
    h.update(np.ascontiguousarray(status, dtype="<i8").tobytes())
    return h.hexdigest()


class _Bad(Exception):
    pass


def _load_chunk(path: str, expect: dict, enum) -> tuple[np.ndarray, np.ndarray]:
    """The chunk at ``path`` if it is exactly the chunk ``expect`` describes, else `_Bad`."""
    if not os.path.isfile(path):  # a FIFO or a device (a link to /dev/zero): never read
        raise _Bad("is not a regular file")
    try:
        with np.load(path, allow_pickle=False) as d:
            keys = set(d.files)
            if keys != {"phase", "status", "meta"}:
                raise _Bad(f"has arrays {sorted(keys)}, expected meta, phase, status")
            phase, status, meta = d["phase"], d["status"], str(d["meta"])
    except _Bad:
        raise
    except Exception as e:  # BadZipFile, EOFError, ValueError (object arrays), OSError, ...
        raise _Bad(f"unreadable ({unreadable_reason(e)})") from None
    try:
        meta = json.loads(meta)
    except ValueError:
        raise _Bad("its metadata is not JSON") from None
    if not isinstance(meta, dict):
        raise _Bad("its metadata is not a JSON object")
    for k, v in expect.items():
        if meta.get(k) != v:
            what = "another sweep" if k == "key" else f"{k} {meta.get(k)!r}, expected {v!r}"
            raise _Bad(f"belongs to {what}" if k == "key" else f"has {what}")
    m = expect["stop"] - expect["start"]
    if phase.shape != (m,) or status.shape != (m,):
        raise _Bad(f"has shapes {phase.shape} and {status.shape}, expected ({m},)")
    why = check_phase_status(phase, status, enum)
    if why:
        raise _Bad(why)
    if meta.get("sha256") != _checksum(phase, status):
        raise _Bad("its checksum does not match its arrays (damaged)")
    secs = meta.get("seconds")
    secs = float(secs) if isinstance(secs, (int, float)) and np.isfinite(secs) else 0.0
    return phase.astype(float), status.astype(np.int64), secs


def save_cached(path: str, module, key: str) -> None:
    """Write an equinox module whose fields are all arrays (e.g. a `LimitCycle`) with ``key``
    (the fingerprint of what it was computed from) and a checksum, atomically."""
    arrays = {f.name: np.asarray(getattr(module, f.name)) for f in dataclasses.fields(module)}
    bad = [k for k, v in arrays.items() if v.dtype == object]
    if bad:
        raise TypeError(f"save_cached: fields {bad} of {type(module).__name__} are not arrays")
    h = hashlib.sha256()
    for k in sorted(arrays):
        _feed(h, arrays[k])
    meta = {"key": key, "type": type(module).__qualname__, "sha256": h.hexdigest()}
    save_npz(
        path, **{f"field_{k}": v for k, v in arrays.items()}, meta=np.asarray(json.dumps(meta))
    )


def load_cached(path: str, cls, key: str):
    """The module `save_cached` wrote at ``path`` for ``key``, or ``None`` if there is none, it
    was computed from something else, or it is damaged (then with a `CheckpointWarning`)."""
    import jax.numpy as jnp

    if not os.path.exists(path):
        return None
    try:
        with np.load(path, allow_pickle=False) as d:
            meta = json.loads(str(d["meta"]))
            arrays = {k[6:]: d[k] for k in d.files if k.startswith("field_")}
        if meta.get("key") != key or meta.get("type") != cls.__qualname__:
            return None
        h = hashlib.sha256()
        for k in sorted(arrays):
            _feed(h, arrays[k])
        if meta.get("sha256") != h.hexdigest():
            raise ValueError("checksum mismatch")
        return cls(**{k: jnp.asarray(v) for k, v in arrays.items()})
    except Exception as e:
        first = (str(e).strip().splitlines() or [type(e).__name__])[0]
        warnings.warn(
            f"cached {cls.__name__} {path} is damaged ({first}); recomputing it",
            CheckpointWarning,
            stacklevel=2,
        )
        return None


def check_max_steps(kwargs: dict) -> None:
    """``max_steps`` in a sweep's solver options must be an integer >= 1 (or None): diffrax
    fails deep inside with "Must have at least one checkpoint" for 0."""
    v = kwargs.get("max_steps")
    if v is not None and not (isinstance(v, (int, np.integer)) and v >= 1):
        raise ValueError(f"max_steps must be an integer >= 1 (or None), got {v!r}")


def chunk_path(checkpoint_dir: str, i: int) -> str:
    return os.path.join(checkpoint_dir, f"chunk_{i:05d}.npz")


# ---------------------------------------------------------------------------------------------
# The chunk loop.


def run_chunks(
    compute: Callable[[int, int], tuple[np.ndarray, np.ndarray]],
    total: int,
    chunk_size: int,
    *,
    key: str,
    describe: dict | None = None,
    checkpoint_dir: str | os.PathLike | None = None,
    processes: bool | None = None,
    progress: bool = True,
    desc: str = "sweep",
    gather_timeout: float | None = None,
    status_enum=PhaseStatus,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Compute ``total`` points in chunks, resuming from valid checkpoints.

    Arguments:
        compute: ``compute(start, stop)`` returns ``(phase, status)`` for points
            ``start:stop`` (NumPy arrays of length ``stop - start``; the caller pads to a fixed
            shape if it wants one compilation for all chunks).
        key: the sweep's fingerprint (see `fingerprint`): everything the results depend on
            except the chunking.
        describe: JSON-able summary of the sweep for the manifest (shown when a folder holds
            another sweep).
        checkpoint_dir: folder of the chunk files and ``manifest.json``.
        processes: split the chunks between `jax.distributed` processes (see
            `jaxphase._distributed.process_split`).
        gather_timeout: seconds a process that finished its chunks waits for the others before
            the final all-gather (default: `jaxphase._distributed.GATHER_TIMEOUT`).
        status_enum: the status codes a loaded chunk may hold (default `PhaseStatus`).

    Returns:
        ``(phase, status, info)``; ``info`` counts chunks ``computed``, ``loaded`` and
        ``rejected`` (damaged or foreign files that were recomputed) by this process, and
        ``chunk_seconds``, the compute seconds of this process's chunks (as recorded when each
        was computed, so a resumed sweep still reports its whole cost).
    """
    from ._distributed import gather_owned, process_split

    size = max(1, min(int(chunk_size), total))
    n_chunks = -(-total // size)
    bounds = [(i * size, min((i + 1) * size, total)) for i in range(n_chunks)]
    phase = np.full(total, np.nan)
    status = np.full(total, int(PhaseStatus.MAX_TIME), dtype=np.int64)
    done = np.zeros(n_chunks, bool)
    rank, nproc = process_split(processes)
    mine = np.arange(n_chunks) % nproc == rank
    info = {"chunks": n_chunks, "computed": 0, "loaded": 0, "rejected": 0, "chunk_seconds": 0.0}
    manifest = {
        "format": FORMAT,
        "key": key,
        "total": total,
        "chunk_size": size,
        "chunks": n_chunks,
        "describe": describe or {},
    }
    if checkpoint_dir is not None:
        checkpoint_dir = os.fspath(checkpoint_dir)
        _check_manifest(checkpoint_dir, manifest)
        write_json(os.path.join(checkpoint_dir, "manifest.json"), manifest, indent=1)
        for i, (a, b) in enumerate(bounds):
            fn = chunk_path(checkpoint_dir, i)
            if not os.path.exists(fn):
                continue
            try:
                phase[a:b], status[a:b], secs = _load_chunk(
                    fn, _expect(key, i, a, b, size, total), status_enum
                )
            except _Bad as e:
                warnings.warn(
                    f"checkpoint {fn} {e}; recomputing it", CheckpointWarning, stacklevel=3
                )
                info["rejected"] += 1
                continue
            done[i] = True
            info["loaded"] += 1
            info["chunk_seconds"] += secs

    bar = None
    if progress and rank == 0:
        from tqdm.auto import tqdm

        pts = np.array([b - a for a, b in bounds])
        label = desc + (f" (process 0 of {nproc})" if nproc > 1 else "")

        def new_bar(initial, note=""):
            return tqdm(
                total=int(pts[mine].sum()),
                initial=initial,
                unit="pt",
                desc=label + note,
                leave=False,
            )

        # The first chunk computed in a process includes compiling its kernels (seconds): it
        # gets a bar of its own, so that the rate and time left are measured on work only.
        bar = new_bar(int(pts[mine & done].sum()), " (compiling, first chunk)")
    first = True
    try:
        for i, (a, b) in enumerate(bounds):
            if done[i] or not mine[i]:
                continue
            t0 = time.perf_counter()
            ph, st = compute(a, b)
            dt = time.perf_counter() - t0
            ph = np.asarray(ph, dtype=float).reshape(-1)
            st = np.asarray(st).astype(np.int64).reshape(-1)
            if ph.shape != (b - a,) or st.shape != (b - a,):
                raise RuntimeError(f"chunk {i}: compute returned {ph.shape}, expected ({b - a},)")
            phase[a:b], status[a:b] = ph, st
            info["computed"] += 1
            info["chunk_seconds"] += dt
            if checkpoint_dir is not None:
                meta = {
                    **_expect(key, i, a, b, size, total),
                    "sha256": _checksum(ph, st),
                    "seconds": dt,
                }
                save_npz(
                    chunk_path(checkpoint_dir, i),
                    phase=ph,
                    status=st,
                    meta=np.asarray(json.dumps(meta)),
                )
            if bar is not None:
                bar.update(b - a)
                if first:
                    n = bar.n
                    bar.close()
                    bar = new_bar(n)
            first = False
    finally:
        if bar is not None:
            bar.close()
    if nproc > 1:
        owned = np.zeros(total, bool)
        for i, (a, b) in enumerate(bounds):
            owned[a:b] = mine[i]
        merged = gather_owned(
            {"phase": phase, "status": status}, owned, nproc, timeout=gather_timeout, tag=key
        )
        phase, status = merged["phase"], merged["status"]
    return phase, status, info


def _expect(key, i, a, b, size, total) -> dict:
    return {
        "format": FORMAT,
        "key": key,
        "index": i,
        "start": a,
        "stop": b,
        "chunk_size": size,
        "total": total,
    }


def _check_manifest(folder: str, new: dict) -> None:
    """Refuse a folder that holds another sweep, or this sweep in other chunks (before any
    file in it is rewritten). A damaged manifest is replaced: each chunk proves itself."""
    path = os.path.join(folder, "manifest.json")
    if not os.path.exists(path):
        return
    try:
        with open(path, encoding="utf-8") as f:
            old = json.load(f)
        if not isinstance(old, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError) as e:
        warnings.warn(
            f"checkpoint manifest {path} is unreadable ({e}); rewriting it (each chunk file is "
            "checked on its own)",
            CheckpointWarning,
            stacklevel=4,
        )
        return
    if old.get("key") != new["key"]:
        a, b = old.get("describe") or {}, new["describe"]
        diff = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
        what = f" ({', '.join(diff)} differ)" if diff else " (model, cycle or settings differ)"
        raise ValueError(
            f"checkpoint_dir {folder!r} holds a different sweep{what}; use another folder or "
            "delete it"
        )
    if old.get("chunk_size") != new["chunk_size"]:
        raise ValueError(
            f"checkpoint_dir {folder!r} holds this sweep in chunks of {old.get('chunk_size')} "
            f"points, not {new['chunk_size']}: resume with chunk_size {old.get('chunk_size')} "
            "(--chunk-size), or use another folder (results depend on the chunking at round-off)"
        )
