"""The plotting library imported in a background thread while a command computes.

matplotlib and `jaxphase.plot` take 0.6-0.9 s to import on a 2-core machine: a sixth of a warm
``jaxphase isochrons`` and of a warm ``jaxphase prc``. A command that writes figures starts this
import first (`start`) and takes the module when it draws (`plot`); meanwhile it traces,
compiles and runs its programs, which release the GIL (XLA compiles and executes in C++), so
the import costs little wall time. The main thread imports none of these modules before `plot`
has joined the thread: the two never import the same module at once.
"""

import importlib
import threading

#: What the figures of `isochrons`, `prc` and `sweep` import (matplotlib through jaxphase.plot,
#: the 3-D axes of `phase_surface`, the contour lines of `phase_map`).
MODULES = ("jaxphase.plot", "mpl_toolkits.mplot3d", "contourpy")

_thread: threading.Thread | None = None


def start(modules=MODULES) -> None:
    """Import ``modules`` in a background (daemon) thread; once per process."""
    global _thread
    if _thread is not None:
        return

    def work():
        for name in modules:
            try:
                importlib.import_module(name)
            except BaseException:  # noqa: BLE001 (the command's own import raises it again)
                return

    _thread = threading.Thread(target=work, name="jaxphase-preload", daemon=True)
    _thread.start()


def plot():
    """`jaxphase.plot`, once the background import (if one was started) has finished; an
    import error is raised here, by the import in this thread."""
    if _thread is not None:
        _thread.join()
    from jaxphase import plot as module

    return module
