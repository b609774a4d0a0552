"""Chunked, resumable sweeps over many points, with checkpoints that cannot lie.

`run_chunks` splits ``total`` points into chunks of ``chunk_size``, computes each with a caller's
function ``compute(start, stop) -> (phase, status)`` and, with a ``checkpoint_dir``, writes every
finished chunk at once (atomically, `jaxphase._files`). Each chunk file carries its own
fingerprint: the sweep's key (a hash of the model's and cycle's actual parameter *values*, the
grid and the settings, `fingerprint`), the chunk index, start, stop, chunk size and total, and a
SHA-256 of its arrays, and the status enum's table of names and codes it was written with.
On resume a chunk file is loaded only if all of that matches, every status code in it has the
same name in that table as in the enum now (so a renumbered code is never read with another
meaning: the chunk is recomputed), and its phases are in [0, 2 pi) (or NaN) with known
`PhaseStatus` codes; any other file is named in a one-line `CheckpointWarning` and
recomputed. A folder holding another sweep, or this sweep in
chunks of another size, is refused with a `ValueError` before anything in it is rewritten.

Used by `isochron_map` (and, through it, the belt's event-mode map).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
import warnings
from collections.abc import Callable

import numpy as np

# Fingerprints of values live with the stored programs' keys (one home, no import circle).
from ._aot import _feed
from ._aot import _Opaque as _Opaque
from ._aot import fingerprint as fingerprint
from ._files import save_npz, write_json
from ._status import PhaseStatus

TWO_PI = 2 * np.pi
#: Version of the chunk/manifest layout (1: the unchecked chunks before issue 12; 2: no status
#: table, before issue 29; 3: each chunk records its status enum's names and codes).
FORMAT = 3
#: The `PhaseStatus` table format-2 chunks of a smooth `isochron_map` were written with (codes
#: 0-7 keep their names today, so those chunks are still read; the event map's format-2 chunks
#: held other codes and are recomputed: ``legacy_status_codes=None``).
LEGACY_PHASE_CODES = {
    "CONVERGED": 0,
    "MAX_TIME": 1,
    "DIVERGED": 2,
    "INVALID_INPUT": 3,
    "EQUILIBRIUM": 4,
    "SOLVER_FAILED": 5,
    "OTHER_ATTRACTOR": 6,
    "ILL_CONDITIONED": 7,
}


class CheckpointWarning(UserWarning):
    """A checkpoint file was damaged or belongs to another sweep: it is recomputed."""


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


def status_table(enum) -> dict[str, int]:
    """``{name: code}`` of ``enum``'s members (its aliases left out): what a chunk records."""
    return {m.name: int(m) for m in enum}


def check_status_names(status, table, enum) -> str | None:
    """Why codes written with ``table`` (``{name: code}``) cannot be read as ``enum``'s, or
    ``None``: every code present must have the same name in both."""
    if not (isinstance(table, dict) and all(isinstance(v, int) for v in table.values())):
        return "its status table is missing or damaged"
    names = {v: k for k, v in table.items()}
    for c in np.unique(np.asarray(status)).tolist():
        then, now = names.get(int(c)), enum.name_of(c)
        if then != now:
            return (
                f"stores status code {int(c)} as {then} where {enum.__name__} {int(c)} is {now} "
                "(written by another jaxphase version)"
            )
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


def _load_chunk(path: str, expect: dict, enum, legacy) -> tuple[np.ndarray, np.ndarray]:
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
    fmt = meta.get("format")
    if fmt == 2 and legacy is not None:
        table = legacy  # before issue 29: no table in the chunk, the caller knows it
    elif fmt == FORMAT:
        table = meta.get("status_codes")
    else:
        raise _Bad(f"has format {fmt!r}, expected {FORMAT}")
    for k, v in expect.items():
        if k != "format" and meta.get(k) != v:
            what = "another sweep" if k == "key" else f"{k} {meta.get(k)!r}, expected {v!r}"
            raise _Bad(f"belongs to {what}" if k == "key" else f"has {what}")
    m = expect["stop"] - expect["start"]
    if phase.shape != (m,) or status.shape != (m,):
        raise _Bad(f"has shapes {phase.shape} and {status.shape}, expected ({m},)")
    why = check_phase_status(phase, status, enum) or check_status_names(status, table, enum)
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
    legacy_status_codes: dict[str, int] | None = LEGACY_PHASE_CODES,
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
        legacy_status_codes: the ``{name: code}`` table that format-2 chunks (written before
            chunks recorded theirs) of this sweep used, or ``None`` to recompute them all.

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
                    fn, _expect(key, i, a, b, size, total), status_enum, legacy_status_codes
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
                    "status_codes": status_table(status_enum),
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
