"""Volterra models (jaxphase/_volterra, jaxphase/_ode/volterra.py): XPPAUT's implicit product
trapezoid against closed forms, an ODE rewrite solved by scipy, its observed order, XPPAUT's own
runs, user-written models and hostile input.

Tolerances: the trapezoid rule (``int{...}``) has global error ~C h^2 and the weakly singular
``int[q]{...}`` (XPPAUT's weights: each cell's exact integral of ``(t-s)^-q`` split between its
ends) ~C h^(2-q); the closed-form checks bound the measured error with a margin of ~2 and check
the observed order as the step halves. XPPAUT's trajectories come back from xpplab in single
precision (its stored data are floats): the same scheme at the same step agrees to ~6e-8
relative, so 3e-7 is the bound.
"""

from __future__ import annotations

import math
import os

import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp

try:
    import xpplab

    EXAMPLES = os.path.join(os.path.dirname(xpplab.__file__), "examples")
except ImportError:  # pragma: no cover
    xpplab = None
    EXAMPLES = None

needs_xpplab = pytest.mark.skipif(xpplab is None, reason="xpplab (XPPAUT's examples) not installed")


def _corpus(name):
    return jp.load_ode(os.path.join(EXAMPLES, name))


def _utrue_error(model, t1, dt):
    sol = jp.volterra_solve(model, t1, dt=dt)
    assert bool(sol.ok)
    ut = np.asarray(model.aux(sol.ts, sol.ys)["utrue"])
    return float(np.max(np.abs(np.asarray(sol.ys[:, 0]) - ut)) / np.max(np.abs(ut)))


# -- closed forms the corpus files carry ----------------------------------------------------------


@needs_xpplab
@pytest.mark.parametrize(
    "name, bound",  # measured relative errors at dt = 0.01: 1.57e-5, 1.57e-5, 4.74e-6
    [
        ("voltex1.ode", 3e-5),
        ("voltex2.ode", 3e-5),
        pytest.param("voltex3.ode", 1e-5, marks=pytest.mark.slow),
    ],
)
def test_corpus_closed_forms_second_order(name, bound):
    """voltex1 (the general kernel (t-t') exp(t'-t)), voltex2 (the same as a convolution) and
    voltex3 (int{cos(t)#u}): ``u`` against the files' ``aux utrue`` on [0, 5], and the
    observed order of the error as the step halves (2 for the trapezoid)."""
    model = _corpus(name)
    assert isinstance(model, jp.ODEFileVolterraOscillator) and model.kind == "volterra"
    e1, e2 = _utrue_error(model, 5.0, 0.02), _utrue_error(model, 5.0, 0.01)
    assert e2 < bound
    assert 1.9 < math.log2(e1 / e2) < 2.1


@needs_xpplab
def test_voltex4_utrue_is_not_its_solution_but_the_corrected_equation_is():
    """voltex4.ode's forcing has ``+exp(-(t+4))`` where ``-1`` makes ``exp(4t)`` exact
    (``int_0^t e^(ts) e^(4s) ds = (e^(t(t+4)) - 1)/(t + 4)``): its error against ``utrue``
    does not shrink with the step (4.66e-3 relative at every step), the corrected equation's
    does, at order 2."""
    corpus = _corpus("voltex4.ode")
    e_file = [_utrue_error(corpus, 1.0, dt) for dt in (0.01, 0.005)]
    assert abs(e_file[0] - e_file[1]) < 1e-3 * e_file[0] and e_file[1] > 4e-3
    fixed = jp.load_ode(
        "u(t)=exp(4*t)+(exp(t*(t+4))-1)/(t+4)-int{exp(t*t')*u}\naux utrue=exp(4*t)\ndone\n"
    )
    e1, e2 = _utrue_error(fixed, 1.0, 0.01), _utrue_error(fixed, 1.0, 0.005)
    assert e2 < 1e-4  # measured 2.6e-5
    assert 1.9 < math.log2(e1 / e2) < 2.1


@needs_xpplab
def test_tstvol2_before_its_instability():
    """Linz's example: ``f1 = 1``, ``f2 = t`` is the solution; it is unstable (the error grows
    past t ~ 3), so it is checked on [0, 1.5] (measured 1.9e-5 at dt = 0.01), second order."""
    model = _corpus("tstvol2.ode")
    errs = []
    for dt in (0.02, 0.01):
        sol = jp.volterra_solve(model, 1.5, dt=dt)
        assert bool(sol.ok)
        y, t = np.asarray(sol.ys), np.asarray(sol.ts)
        errs.append(max(np.max(np.abs(y[:, 0] - 1)), np.max(np.abs(y[:, 1] - t))))
    assert errs[1] < 5e-5
    assert 1.8 < math.log2(errs[0] / errs[1]) < 2.2


# -- an exponential kernel rewritten as an ODE (scipy) ---------------------------------------------

_EXP_KERNEL = """# an integro-differential equation whose memory is an ODE: w = int{exp(-t)#u}, w' = u - w
par a=0.5, c=2
u' = -u + a*int{exp(-c*t)#u} + cos(t)
init u=1
done
"""


def _scipy_exp_kernel(ts, a=0.5, c=2.0):
    from scipy.integrate import solve_ivp

    def f(t, z):
        u, w = z
        return [-u + a * w + math.cos(t), u - c * w]

    sol = solve_ivp(f, (0, ts[-1]), [1.0, 0.0], t_eval=ts, rtol=1e-12, atol=1e-13, method="DOP853")
    return sol.y.T


def test_exponential_kernel_against_scipy(tmp_path):
    """``u' = -u + a int_0^t e^(-c(t-s)) u(s) ds + cos t`` (a user-written .ode): the integral
    ``w`` satisfies ``w' = u - c w``, so (u, w) is an ODE, solved by scipy at rtol 1e-12.
    jaxphase's u and its integral agree to the trapezoid's error (measured 1.2e-5 at dt =
    0.01 on [0, 6]), at order 2; the integral at each point is the solution's own."""
    path = tmp_path / "expkernel.ode"
    path.write_text(_EXP_KERNEL)
    model = jp.load_ode(str(path))
    assert model.integral_equations == (False,) and model.singular_exponents == (0.0,)
    errs = []
    for dt in (0.02, 0.01):
        sol = jp.volterra_solve(model, 6.0, dt=dt)
        assert bool(sol.ok)
        ref = _scipy_exp_kernel(np.asarray(sol.ts))
        got = np.stack([np.asarray(sol.ys[:, 0]), np.asarray(sol.integrals[:, 0])], axis=1)
        errs.append(float(np.max(np.abs(got - ref))))
    assert errs[1] < 3e-5
    assert 1.9 < math.log2(errs[0] / errs[1]) < 2.1
    # a batch through jp.simulate: each row its own run (the step 0.05 divides the spacing)
    sim = jp.simulate(model, jnp.array([[1.0], [2.0]]), 3.0, num_samples=61)
    one = jp.volterra_solve(model, 3.0, y0=jnp.array([2.0]), dt=0.05)
    assert sim.ys.shape == (2, 61, 1) and bool(jnp.all(sim.ok))
    np.testing.assert_allclose(np.asarray(sim.ys[1, :, 0]), np.asarray(one.ys[:, 0]), rtol=1e-13)
    # a parameter override reaches the kernel (K is evaluated with the model's parameters)
    sol = jp.volterra_solve(jp.load_ode(str(path), c=1.0), 6.0, dt=0.01)
    ref = _scipy_exp_kernel(np.asarray(sol.ts), c=1.0)
    assert np.max(np.abs(np.asarray(sol.ys[:, 0]) - ref[:, 0])) < 3e-5


# -- the weakly singular kernel int[q] ------------------------------------------------------------


_QS = [pytest.param(0.25, marks=pytest.mark.slow), 0.5, pytest.param(0.75, marks=pytest.mark.slow)]


@pytest.mark.parametrize("q", _QS)
def test_abel_integrals(q):
    """``int[q]{1#1} = int_0^t (t-s)^-q ds = t^(1-q)/(1-q)``: XPPAUT's weights integrate a
    constant exactly (to rounding, 1e-13); ``int[q]{1#t'} = t^(2-q)/((1-q)(2-q))`` converges at
    the scheme's order ``2 - q`` (measured 1.72, 1.49, 1.25)."""
    model = jp.load_ode(f"u(t)=int[{q}]{{1#1}}\nw(t)=int[{q}]{{1#t'}}\ndone\n")
    assert model.singular_exponents == (q, q)
    errs = []
    for dt in (0.02, 0.01):
        sol = jp.volterra_solve(model, 2.0, dt=dt)
        t, y = np.asarray(sol.ts), np.asarray(sol.ys)
        assert np.max(np.abs(y[:, 0] - t ** (1 - q) / (1 - q))) < 1e-13
        errs.append(np.max(np.abs(y[:, 1] - t ** (2 - q) / ((1 - q) * (2 - q)))))
    order = math.log2(errs[0] / errs[1])
    assert abs(order - (2 - q)) < 0.06


@pytest.mark.parametrize("q", _QS)
def test_product_trapezoid_is_second_order(q):
    """``quadrature="product-trapezoid"`` (the exact integral of ``(t-s)^-q`` times the linear
    interpolant): exact for a linear integrand (1e-13), order 2 for ``t'^2`` (``int_0^t
    (t-s)^-q s^2 ds = 2 t^(3-q)/((1-q)(2-q)(3-q))``; measured 2.00, 1.99, 1.96)."""
    model = jp.load_ode(f"w(t)=int[{q}]{{1#t'}}\nz(t)=int[{q}]{{1#t'*t'}}\ndone\n")
    errs = []
    for dt in (0.02, 0.01):
        sol = jp.volterra_solve(model, 2.0, dt=dt, quadrature="product-trapezoid")
        t, y = np.asarray(sol.ts), np.asarray(sol.ys)
        assert np.max(np.abs(y[:, 0] - t ** (2 - q) / ((1 - q) * (2 - q)))) < 1e-13
        errs.append(np.max(np.abs(y[:, 1] - 2 * t ** (3 - q) / ((1 - q) * (2 - q) * (3 - q)))))
    assert 1.9 < math.log2(errs[0] / errs[1]) < 2.1


def test_abel_equation_of_the_second_kind():
    """``u(t) = t + (4/3) t^(3/2) - int_0^t (t-s)^-1/2 u(s) ds`` has the solution ``u = t``: the
    product trapezoid rule is exact on it (the implicit solve included; 1e-12), XPPAUT's weights
    converge at order ~1.5 (measured 3.0e-4 at h = 0.01 on [0, 2], order 1.45)."""
    model = jp.load_ode("u(t)=t+(4/3)*t^1.5-int[.5]{1#u}\ndone\n")
    sol = jp.volterra_solve(model, 2.0, dt=0.05, quadrature="product-trapezoid")
    assert bool(sol.ok) and np.max(np.abs(np.asarray(sol.ys[:, 0] - sol.ts))) < 1e-12
    errs = []
    for dt in (0.02, 0.01):
        sol = jp.volterra_solve(model, 2.0, dt=dt)
        errs.append(float(np.max(np.abs(np.asarray(sol.ys[:, 0] - sol.ts)))))
    assert errs[1] < 6e-4
    assert 1.4 < math.log2(errs[0] / errs[1]) < 1.6
    with pytest.raises(ValueError, match="quadrature must be one of"):
        jp.volterra_solve(model, 1.0, quadrature="simpson")


# -- jp.simulate, the API kind, failures ----------------------------------------------------------


class _Renewal(jp.AbstractVolterraOscillator):
    """``u(t) = sin t + int_0^t u(s) ds``: ``u' = cos t + u``, ``u = (e^t + sin t - cos t)/2``."""

    state_names = ("u",)
    integral_equations = (True,)
    singular_exponents = (0.0,)
    volterra_step = 0.01

    def integrand(self, t, s, y_s, args=None):
        return y_s[:1]

    def volterra_field(self, t, y, integrals, args=None):
        return jnp.sin(t) + integrals

    @property
    def default_y0(self):
        return jnp.zeros(1)


def test_python_api_model_and_simulate():
    """A user subclass of `AbstractVolterraOscillator` through `jp.simulate` (the kind's
    `_simulate` hook, at its ``volterra_step``): the closed form to the trapezoid's error
    (measured 2.4e-5 relative at h = 0.01 on [0, 3]); the samples are the solver's own grid
    points."""
    model = _Renewal()
    sim = jp.simulate(model, jnp.zeros(1), 3.0, num_samples=31)  # 10 steps per sample
    assert bool(sim.ok)
    t = np.asarray(sim.ts)
    exact = (np.exp(t) + np.sin(t) - np.cos(t)) / 2
    assert np.max(np.abs(np.asarray(sim.ys[:, 0]) - exact)) / np.max(exact) < 5e-5
    sol = jp.volterra_solve(model, 3.0, dt=0.01)
    np.testing.assert_allclose(np.asarray(sim.ys[:, 0]), np.asarray(sol.ys[::10, 0]), rtol=1e-13)
    with pytest.raises(ValueError, match="Volterra model: its right-hand side needs"):
        model.vector_field(0.0, jnp.zeros(1))


def test_cycle_verbs_refuse_with_one_line():
    model = jp.load_ode("x'=-x+int{exp(-t)#x}\ninit x=1\ndone\n")
    for call in (
        lambda: jp.find_limit_cycle(model),
        lambda: jp.asymptotic_phase(model, None, jnp.ones(1)),
        lambda: jp.phase_response(model, None),
        # isochron_map checks its cycle argument first; its hook says the same
        lambda: model._isochron_map(None, None, None),
    ):
        with pytest.raises(ValueError, match="not an autonomous flow") as e:
            call()
        assert "\n" not in str(e.value)


def test_newton_failure_is_nan_and_not_ok():
    """``u = u^2 + 1 + ...`` has no real solution: not ok, NaN (never a silent value)."""
    model = jp.load_ode("u(t)=u*u+1+int{0*u}\ndone\n")
    sol = jp.volterra_solve(model, 1.0, dt=0.1)
    assert not bool(sol.ok) and np.all(np.isnan(np.asarray(sol.ys)))
    sim = jp.simulate(model, model.default_y0, 1.0, num_samples=11)
    assert not bool(sim.ok)


def test_comment_after_integral_and_volt_statement():
    """``#`` inside ``int{K#u}`` separates the kernel; after it, a comment; ``volt u = ...`` is
    ``u(t) = ...``."""
    a = jp.load_ode("u(t)=sin(t)-int{cos(t)#u}  # voltex3\ndone\n")
    b = jp.load_ode("volt u=sin(t)-int{cos(t)#u}\ndone\n")
    sa, sb = jp.volterra_solve(a, 2.0, dt=0.05), jp.volterra_solve(b, 2.0, dt=0.05)
    np.testing.assert_array_equal(np.asarray(sa.ys), np.asarray(sb.ys))
    assert a.kernel_names == ("int{cos(t)#u}",)


@pytest.mark.parametrize(
    "text, line, match",
    [
        ("u(t)=int[1.5]{1#u}\n", 1, r"must be a number in \[0, 1\)"),
        ("u(t)=int[q]{1#u}\n", 1, r"must be a number in \[0, 1\)"),
        ("x'=-x+int{x#x}\n", 1, "K of int{x#x} reads 'x'"),
        ("x'=-x+int{exp(-t)#int{x}}\n", 1, "nested integrals"),
        ("x'=-x\naux w=int{x}\n", 2, "aux w reads a Volterra integral"),
        ("x'=-x+w\nw=int{x}\ny'=int{w}\n", 3, "reads 'w', which holds an integral"),
        ("x'=-x+int{x\n", 1, "without a closing"),
        ("x[1..2]'=-x[j]+int{x[j]}\n", 1, "in an array line"),
        ("p tau=1\nx'=-delay(x,tau)+int{x}\n", 2, "together with delay"),
        ("x'=-x+int{x}\nglobal 1 {x-1} {x=0}\n", 2, "together with a global event"),
        ("f(a)=int{a}\nx'=f(x)\n", 1, "user function f"),
        ("volt u\n", 1, "expected 'volt name = expression'"),
        ("x'=__int0+int{x}\n", 1, "reserved"),
        ("x'=-x" + "+int{x}" * 51 + "\n", 1, "more than 50 integrals"),
    ],
)
def test_refusals_name_file_line_and_construct(text, line, match):
    with pytest.raises(jp.ODEFileError, match=match) as e:
        jp.load_ode(text + "done\n")
    assert e.value.line == line and e.value.construct == "volterra"
    assert "\n" not in str(e.value)


def test_huge_integrand_refused_by_size():
    """An integrand that inlines to 2^40 operations is refused at load, as a right-hand side
    would be (the .ode file is untrusted input)."""
    text = "f0(a)=a\n" + "".join(f"f{i}(a)=f{i - 1}(a)+f{i - 1}(a)\n" for i in range(1, 41))
    with pytest.raises(jp.ODEFileError, match="the largest part is the integral") as e:
        jp.load_ode(text + "x'=-x+int{f40(x)}\ndone\n")
    assert e.value.construct == "size" and e.value.line == 42


# -- XPPAUT's own runs ------------------------------------------------------------------------------


def _xppaut_difference(name, total):
    model = _corpus(name)
    sol = jp.volterra_solve(model, total, dt=0.05)
    assert bool(sol.ok)
    m = xpplab.load(os.path.join(EXAMPLES, name))
    try:
        run = m.run(total=total, dt=0.05)
        want = np.stack([np.asarray(run[v]) for v in m.variables], axis=1)
    finally:
        m.close()
    got = np.asarray(sol.ys)
    assert want.shape == got.shape
    # row 0 is XPPAUT's stored initial data (its integral equations' values are solved when
    # the run starts, the first step): compared from row 1
    return float(np.max(np.abs(got[1:] - want[1:])) / max(1.0, np.max(np.abs(want[1:]))))


_XPP_FILES = [
    ("voltex1.ode", 5.0),
    ("angela.ode", 5.0),
    ("lamvolt.ode", 5.0),
]
_XPP_MORE = [
    ("tstvol3.ode", 5.0),
    ("voltex2.ode", 5.0),
    ("voltex3.ode", 5.0),
    ("voltex4.ode", 1.0),
    ("tstvol2.ode", 2.0),
    ("gausvolt.ode", 5.0),
    ("mlvolt.ode", 5.0),
    ("cuplamdif.ode", 5.0),
]


@needs_xpplab
@pytest.mark.parametrize("name, total", _XPP_FILES)
def test_xppaut_runs_at_its_step(name, total):
    """The same scheme at XPPAUT's step (dt = 0.05): an integral equation with the general
    kernel (voltex1), an integral inside an ODE's function call (angela), four coupled int[.5]
    equations (lamvolt). Measured 2.6e-8 to 2.9e-8 relative (xpplab's single-precision data)."""
    assert _xppaut_difference(name, total) < 3e-7


@needs_xpplab
@pytest.mark.slow
@pytest.mark.parametrize("name, total", _XPP_MORE)
def test_xppaut_runs_rest_of_corpus(name, total):
    """The other loadable Volterra files of the corpus, among them an ODE with an integral
    equation of its state (tstvol3) and ODEs coupled to int[.5] equations (mlvolt): measured
    up to 5.5e-8 (mlvolt)."""
    assert _xppaut_difference(name, total) < 3e-7
