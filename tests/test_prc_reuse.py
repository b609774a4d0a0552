"""`AdjointPRC(reuse_cycle=True)` (the default): the PRC is the cycle's own adjoint samples
where its phases are on the cycle's grid, checked against this call's model, and integrated
again otherwise.

Tolerances: the served samples are the cycle's adjoint at rtol 1e-12; a second integration at
AdjointPRC's rtol 1e-11 agreed with them to 5.4e-10 of max |Z| (Van der Pol), 2.9e-10
(Morris-Lecar), 8.1e-11 (XPPAUT's ml1.ode), 1.7e-10 (Stuart-Landau); 2e-9 leaves room. Against
the Stuart-Landau closed form the served samples were 8.4e-11 off, the second integration 2.0e-10.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import jaxphase as jp

REL = 2e-9


class Hopf(jp.AbstractOscillator):
    """A user subclass: the Hopf normal form with frequency ``w`` (period 2 pi / w)."""

    w: float = 2.0
    n = 2
    state_names = ("x", "y")

    def vector_field(self, t, y, args):
        x, v = y
        r2 = x * x + v * v
        return jnp.stack([x - self.w * v - r2 * x, self.w * x + v - r2 * v])

    @property
    def default_y0(self):
        return jnp.array([0.5, 0.0])

    @property
    def period_hint(self):
        return 2 * np.pi / self.w


def _hopf_fn(t, y, p):
    x, v = y
    r2 = x * x + v * v
    return jnp.stack([x - p["w"] * v - r2 * x, p["w"] * x + v - r2 * v])


# Morris-Lecar as an XPPAUT file (the parameter values of XPPAUT's ml1.ode: a cycle of period
# 8.979 in its dimensionless units).
_ML_ODE = """# Morris-Lecar
par gl=.5,gca=1,gk=2,vk=-.7,vl=-.5,vca=1
par v1=.01,v2=.145,v3=.1,v4=.15,i=.2,phi=.333
minf(v)=.5*(1+tanh((v-v1)/v2))
winf(v)=.5*(1+tanh((v-v3)/v4))
lamw(v)=cosh((v-v3)/(2*v4))
v'=gl*(vl-v)+gk*w*(vk-v)-gca*minf(v)*(v-vca)+i
w'=phi*lamw(v)*(winf(v)-w)
init v=.05,w=0
done
"""


def _user_model(kind, tmp_path):
    if kind == "ODEOscillator":
        return jp.ODEOscillator(_hopf_fn, {"w": 2.0}, y0=[0.5, 0.0])
    if kind == "subclass":
        return Hopf()
    path = tmp_path / "ml.ode"
    path.write_text(_ML_ODE)
    return jp.load_ode(str(path))


@pytest.mark.parametrize("kind", ["ODEOscillator", "subclass", "ode-file"])
def test_served_samples_match_a_second_integration(kind, tmp_path):
    model = _user_model(kind, tmp_path)
    cycle = jp.find_limit_cycle(model)
    prc = jp.phase_response(model, cycle, num_points=128)
    again = jp.phase_response(model, cycle, method=jp.AdjointPRC(reuse_cycle=False), num_points=128)
    assert prc.summary() == {"SUCCESS": 128} and again.summary() == {"SUCCESS": 128}
    np.testing.assert_array_equal(prc.Z, np.asarray(cycle.Z)[:: cycle.num_points // 128])
    scale = float(np.max(np.abs(again.Z)))
    assert np.max(np.abs(np.asarray(prc.Z) - np.asarray(again.Z))) < REL * scale
    assert np.max(np.abs(np.asarray(prc.dZ) - np.asarray(again.dZ))) < 10 * REL * float(
        np.max(np.abs(again.dZ))
    )
    # The reported residual is the cycle's own adjoint residual (before renormalisation).
    assert float(prc.normalisation_error) >= float(cycle.normalisation_error)
    assert float(prc.normalisation_error) < 1e-8


def test_off_grid_phases_are_integrated(vdp):
    model, cycle = vdp
    # 100 does not divide the cycle's 8192 samples: the adjoint is integrated again, and the
    # result is the reuse_cycle=False one bit for bit.
    off = jp.phase_response(model, cycle, num_points=100)
    ref = jp.phase_response(model, cycle, method=jp.AdjointPRC(reuse_cycle=False), num_points=100)
    np.testing.assert_array_equal(off.Z, ref.Z)
    assert off.summary() == {"SUCCESS": 100}


def test_a_cycle_of_another_model_is_not_served(vdp):
    model, cycle = vdp  # Van der Pol, mu = 1
    other = jp.VanDerPol(mu=1.5)
    prc = jp.phase_response(other, cycle, num_points=64)
    # The samples are not this model's PRC: Z . F misses omega, so no phase is SUCCESS.
    assert prc.summary() == {"NOT_NORMALISED": 64}
    assert np.all(np.isnan(np.asarray(prc.Z)))
    assert float(prc.normalisation_error) > 1e-3


@pytest.mark.parametrize("bad", ["residual", "nan-residual", "nan-Z"])
def test_a_cycle_whose_adjoint_failed_is_not_served(vdp, bad):
    model, cycle = vdp
    if bad == "residual":
        cycle = eqx.tree_at(lambda c: c.normalisation_error, cycle, jnp.asarray(1e-3))
        want = {"NOT_NORMALISED": 64}
    elif bad == "nan-residual":
        cycle = eqx.tree_at(lambda c: c.normalisation_error, cycle, jnp.asarray(jnp.nan))
        want = {"NOT_NORMALISED": 64}
    else:
        cycle = eqx.tree_at(lambda c: c.Z, cycle, cycle.Z.at[::128].set(jnp.nan))
        want = {"SOLVER_FAILED": 64}
    prc = jp.phase_response(model, cycle, num_points=64)
    assert prc.summary() == want
    assert np.all(np.isnan(np.asarray(prc.Z)))
