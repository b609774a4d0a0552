"""Build and call the hand-written C peer of jaxphase's asymptotic-phase kernel
(benchmarks/peer_kernel.c) for the Van der Pol oscillator; benchmark-only.

The library is compiled on first use with the system C compiler (``cc``, or ``$CC``) at
``-O3 -march=native`` with OpenMP when the compiler has it, into a cache folder keyed by the
source's hash, and loaded with ctypes. It reads jaxphase's own cycle arrays (states, velocities,
Z) and the solver's tableau, so both compute the same thing.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile

import numpy as np

import jaxphase as jp
from jaxphase._interp import periodic_slopes
from jaxphase._phase import cycle_scales

HERE = os.path.dirname(os.path.abspath(__file__))
SOURCE = os.path.join(HERE, "peer_kernel.c")


def build(stages: int) -> tuple[ctypes.CDLL, dict]:
    """Compile (once per source version and stage count) and load the peer. Returns (library,
    build info)."""
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        raise RuntimeError("no C compiler (cc) found: the C peer cannot be built")
    src = open(SOURCE, "rb").read()
    key = hashlib.sha256(src + bytes([stages])).hexdigest()[:16]
    cache = os.path.join(tempfile.gettempdir(), "jaxphase-bench-peer")
    os.makedirs(cache, exist_ok=True)
    lib = os.path.join(cache, f"peer_{key}.so")
    flags = ["-O3", "-march=native", "-shared", "-fPIC", f"-DNS={stages}"]
    openmp = True
    if not os.path.exists(lib):
        tmp = lib + f".{os.getpid()}.tmp"
        try:
            subprocess.run([cc, *flags, "-fopenmp", SOURCE, "-o", tmp, "-lm"], check=True)
        except subprocess.CalledProcessError:
            openmp = False  # no OpenMP: one thread
            subprocess.run([cc, *flags, SOURCE, "-o", tmp, "-lm"], check=True)
        os.replace(tmp, lib)
    version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout
    dll = ctypes.CDLL(lib)
    info = {"compiler": version.splitlines()[0], "flags": " ".join(flags), "openmp": openmp}
    return dll, info


def _ptr(a, kind=ctypes.c_double):
    return a.ctypes.data_as(ctypes.POINTER(kind))


class Peer:
    """The C peer bound to one Van der Pol model and its jaxphase cycle."""

    def __init__(self, model: jp.VanDerPol, cycle, solver=None):
        import diffrax as dfx

        solver = dfx.Dopri8() if solver is None else solver
        tab = solver.tableau
        ns = len(tab.a_lower) + 1
        self.dll, self.info = build(ns)
        a = np.zeros((ns, ns))
        for i, row in enumerate(tab.a_lower):
            a[i + 1, : i + 1] = np.asarray(row, dtype=float)
        b_sol = np.asarray(tab.b_sol, dtype=float)
        cs = np.concatenate([[0.0], np.asarray(tab.c, dtype=float)])
        # The same test as `_kernel`: the last stage is the next step's first.
        fsal = bool(tab.fsal) and cs[-1] == 1.0 and np.allclose(a[-1, :-1], b_sol[:-1])
        self.tab = dict(
            ns=ns,
            a=np.ascontiguousarray(a),
            c=cs,
            bs=b_sol,
            be=np.asarray(tab.b_error, dtype=float),
            fsal=int(fsal),
            order=float(solver.error_order(None)),
        )
        center, scale = (np.asarray(v, dtype=float) for v in cycle_scales(cycle))
        omega = float(cycle.omega)
        states = np.ascontiguousarray(np.asarray(cycle.states, dtype=float))
        vel = np.asarray(cycle.velocities, dtype=float)
        z = np.ascontiguousarray(np.asarray(cycle.Z, dtype=float))
        m = states.shape[0]
        mults = np.abs(np.asarray(cycle.floquet_multipliers)[1:])
        self.cyc = dict(
            m=m,
            stride=max(1, m // 512),
            states=states,
            slopes=np.ascontiguousarray(vel / omega),
            z=z,
            zslopes=np.ascontiguousarray(np.asarray(periodic_slopes(cycle.Z), dtype=float)),
            center=center,
            scale=scale,
        )
        self.mu, self.T, self.omega = float(model.mu), float(cycle.period), omega
        self.rho2 = float(mults.max() ** 2) if mults.size else 0.0
        self.escape_speed = 1e3 * float(np.max(np.abs(vel) / scale))
        f = self.dll.peer_phase
        f.restype = ctypes.c_int

    def __call__(
        self,
        y0s,
        *,
        rtol=1e-9,
        atol=1e-9,
        phase_tol=1e-9,
        max_periods=60,
        escape_radius=1e3,
        max_steps=100_000,
        threads=None,
    ):
        """Phases (rad, NaN unless status 0), statuses (PhaseStatus codes), times, step counts."""
        y = np.ascontiguousarray(np.asarray(y0s, dtype=float).reshape(-1, 2))
        n = y.shape[0]
        phase, time = np.empty(n), np.empty(n)
        status, steps = np.empty(n, dtype=np.int32), np.empty(n, dtype=np.int64)
        threads = os.cpu_count() if threads is None else threads
        t, c = self.tab, self.cyc
        d, i, lg = ctypes.c_double, ctypes.c_int, ctypes.c_long
        rc = self.dll.peer_phase(
            i(n), _ptr(y), i(t["ns"]), _ptr(t["a"]), _ptr(t["c"]), _ptr(t["bs"]), _ptr(t["be"]),
            i(t["fsal"]), d(t["order"]), i(c["m"]), i(c["stride"]), _ptr(c["states"]),
            _ptr(c["slopes"]), _ptr(c["z"]), _ptr(c["zslopes"]), _ptr(c["center"]),
            _ptr(c["scale"]), d(self.mu), d(self.T), d(self.omega), d(rtol), d(atol),
            d(phase_tol), d(self.rho2), d(escape_radius), d(self.escape_speed), i(max_periods),
            lg(max_steps), d(self.T / 64), i(threads), _ptr(phase), _ptr(status, ctypes.c_int),
            _ptr(time), _ptr(steps, ctypes.c_long),
        )  # fmt: skip
        if rc != 0:
            raise RuntimeError(f"peer_phase failed ({rc})")
        return phase, status, time, steps
