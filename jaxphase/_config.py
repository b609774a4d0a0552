"""Numerical precision.

jaxphase needs float64: a phase accurate to 1e-6 rad after tens of periods of integration, Newton
shooting to 1e-11 and Floquet multipliers of order 1e-4 are out of reach in float32 (it caps phase
accuracy near 1e-5). Importing jaxphase therefore turns on ``jax_enable_x64``, as if you had
called ``jax.config.update("jax_enable_x64", True)`` yourself. Set the environment variable
``JAXPHASE_ENABLE_X64=0`` before the import to keep JAX's float32 default (at your own risk).

It also turns on JAX's persistent compilation cache (see `_cache_dir`; opt out with
``JAXPHASE_CACHE_DIR=off``), unless ``jax_compilation_cache_dir`` is already set. The same
folder keeps jaxphase's exported (traced) kernels, ``exported/`` (`jaxphase._aot`; off with
``JAXPHASE_EXPORT=0``, and whenever the compilation cache is not jaxphase's own).
"""

import os

import jax

if os.environ.get("JAXPHASE_ENABLE_X64", "1") != "0":
    jax.config.update("jax_enable_x64", True)


#: Whether `jaxphase.plot` draws figures without pyplot (`matplotlib.figure.Figure`, not
#: registered with pyplot's figure manager): set by the command line, which only writes files.
#: pyplot's import is 0.35 s of a warm ``jaxphase prc``; a figure a script or a notebook gets
#: stays pyplot's (``plt.show()``, inline display).
headless_figures = False

#: Whether a program traced and compiled for the first time says so in one line on stderr (a
#: terminal only: `jaxphase._aot._announce`). Off with ``JAXPHASE_QUIET=1``; the command line,
#: which says what it does in its own words, turns it off.
announce_compiles = os.environ.get("JAXPHASE_QUIET", "0") in ("", "0")


def _cache_dir() -> str | None:
    """Where compiled kernels are kept between processes: ``$JAXPHASE_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/jaxphase``, else ``~/.cache/jaxphase``; ``JAXPHASE_CACHE_DIR=0`` or ``off``
    disables it."""
    env = os.environ.get("JAXPHASE_CACHE_DIR")
    if env is not None:
        return None if env.strip().lower() in ("", "0", "off", "false", "no") else env
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "jaxphase")


def writable(folder: str) -> bool:
    """Whether jaxphase may write into the existing ``folder``: the system allows it and the
    folder has a write permission bit set (a folder made read-only on purpose is honoured even
    for root, whom the system would let write)."""
    try:
        mode = os.stat(folder).st_mode
    except OSError:
        return False
    return bool(mode & 0o222) and os.access(folder, os.W_OK | os.X_OK)


def _warn(message: str) -> None:
    import warnings

    warnings.warn_explicit(message, UserWarning, filename="jaxphase", lineno=0)


# A persistent compilation cache, so that a second process (a CLI command, a fresh notebook
# kernel) does not compile again. Left alone where the user configured one already.
#
# A cache folder that exists but cannot be written (shared, mounted read-only, restored from
# elsewhere) is read and never written: JAX reads compiled programs from it but is told never to
# write one (a minimum compile time no compilation reaches), and `jaxphase._aot` reads stored
# programs but writes none. One warning line says so. A folder that cannot be created degrades
# to no cache, with one warning line.
_CACHE = _cache_dir()
_READ_ONLY = False
if _CACHE is not None and not jax.config.jax_compilation_cache_dir:
    try:
        os.makedirs(_CACHE, exist_ok=True)
    except OSError as e:
        if not os.path.isdir(_CACHE):
            _warn(
                f"jaxphase: cannot create the cache folder {_CACHE} ({e.strerror}); running without a cache"
            )
            _CACHE = None
    if _CACHE is not None:
        _READ_ONLY = not writable(_CACHE)
        jax.config.update("jax_compilation_cache_dir", _CACHE)
        if _READ_ONLY:
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 1e300)
            _warn(
                f"jaxphase: the cache folder {_CACHE} is read-only; compiled and stored "
                "programs are read from it, new ones are not written"
            )
        else:
            # jaxphase's kernels take 0.2-10 s to compile: cache them all, not only those over
            # 1 s.
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.1)
