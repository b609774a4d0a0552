"""Atomic file writes: every file jaxphase writes goes through `atomic_write`.

A file is written to a unique temporary name in its own folder (``tempfile.mkstemp``, so two
processes writing the same file never share a temp name), flushed and ``fsync``-ed, then
renamed over the target with ``os.replace`` (atomic on POSIX and Windows within one file
system). A crash, a kill or a full disk therefore leaves either the old file or the new one,
never a truncated one; a failed write removes its temp file and raises an `OSError` naming the
target and the cause.
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
import os
import tempfile
from collections.abc import Callable, Iterator


def _error(path: str, e: BaseException) -> OSError:
    cause = getattr(e, "strerror", None) or str(e) or type(e).__name__
    err = OSError(getattr(e, "errno", None), f"cannot write file ({cause})", path)
    return err


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "wb") -> Iterator[io.IOBase]:
    """Open a temp file next to ``path`` for writing; on success rename it onto ``path``.

    ``mode`` is ``"wb"`` (binary) or ``"w"`` (UTF-8 text). The folder is created if needed.

    Example:
        >>> with atomic_write("out/summary.json", "w") as f:
        ...     f.write("{}")
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"mode must be 'wb' or 'w', got {mode!r}")
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    base = os.path.basename(path)
    try:
        os.makedirs(folder, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{base}.", suffix=".tmp", dir=folder)
    except OSError as e:
        raise _error(path, e) from e
    try:
        # mkstemp makes the file private (0600); give it the permissions a plain open() would.
        os.chmod(tmp, 0o666 & ~_umask())
    except OSError:
        pass
    try:
        with os.fdopen(fd, mode, **({"encoding": "utf-8"} if mode == "w" else {})) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        if isinstance(e, OSError):
            raise _error(path, e) from e
        raise
    _fsync_folder(folder)


def _umask() -> int:
    global _UMASK
    if _UMASK is None:
        _UMASK = os.umask(0o022)
        os.umask(_UMASK)
    return _UMASK


_UMASK: int | None = None


def _fsync_folder(folder: str) -> None:
    # Make the rename itself durable (where the platform allows opening a folder).
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_with(path: str | os.PathLike, writer: Callable[[io.IOBase], object]) -> None:
    """``writer(f)`` on a binary file object, atomically (see `atomic_write`)."""
    with atomic_write(path, "wb") as f:
        writer(f)


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_write(path, "w") as f:
        f.write(text)


def write_json(path: str | os.PathLike, obj, **kwargs) -> None:
    """``json.dump(obj)`` to ``path`` atomically (``kwargs`` go to `json.dumps`)."""
    write_text(path, json.dumps(obj, **kwargs))


def save_npz(path: str | os.PathLike, *, compressed: bool = False, **arrays) -> None:
    """``numpy.savez`` (or ``savez_compressed``) to ``path`` atomically."""
    import numpy as np

    save = np.savez_compressed if compressed else np.savez
    write_with(path, lambda f: save(f, **arrays))


def save_csv(path: str | os.PathLike, table, **kwargs) -> None:
    """``numpy.savetxt(table, **kwargs)`` to ``path`` atomically."""
    import numpy as np

    write_with(path, lambda f: np.savetxt(f, table, **kwargs))


def save_figure(fig, path: str | os.PathLike, **kwargs) -> None:
    """``fig.savefig`` to ``path`` atomically; the format comes from ``path``'s suffix (the
    temp name has none), default PNG."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lstrip(".").lower()
    kwargs.setdefault("format", ext or "png")
    write_with(path, lambda f: fig.savefig(f, **kwargs))


def check_writable_folder(folder: str | os.PathLike) -> None:
    """Raise an `OSError` naming ``folder`` unless it is (or can be created as) a writable
    folder. Nothing is created: a command can refuse a bad output folder before any
    computation without leaving anything behind."""
    folder = os.path.abspath(os.fspath(folder))
    probe = folder
    while not os.path.exists(probe):
        parent = os.path.dirname(probe)
        if parent == probe:
            break
        probe = parent
    if not os.path.isdir(probe):
        raise OSError(errno.ENOTDIR, f"{probe} is not a folder", os.fspath(folder))
    if not os.access(probe, os.W_OK | os.X_OK):
        raise OSError(errno.EACCES, f"{probe} is not writable", os.fspath(folder))
