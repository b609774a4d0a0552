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


def _cache_dir() -> str | None:
    """Where compiled kernels are kept between processes: ``$JAXPHASE_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/jaxphase``, else ``~/.cache/jaxphase``; ``JAXPHASE_CACHE_DIR=0`` or ``off``
    disables it."""
    env = os.environ.get("JAXPHASE_CACHE_DIR")
    if env is not None:
        return None if env.strip().lower() in ("", "0", "off", "false", "no") else env
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "jaxphase")


# A persistent compilation cache, so that a second process (a CLI command, a fresh notebook
# kernel) does not compile again. Left alone where the user configured one already.
_CACHE = _cache_dir()
if _CACHE is not None and not jax.config.jax_compilation_cache_dir:
    try:
        os.makedirs(_CACHE, exist_ok=True)
        jax.config.update("jax_compilation_cache_dir", _CACHE)
        # jaxphase's kernels take 0.2-10 s to compile: cache them all, not only those over 1 s.
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.1)
    except OSError:  # an unwritable home: run without the cache
        _CACHE = None
