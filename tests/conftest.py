import os

os.environ.setdefault("MPLBACKEND", "Agg")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import pytest  # noqa: E402

import jaxphase as jp  # noqa: E402


@pytest.fixture(scope="session")
def vdp():
    model = jp.VanDerPol(mu=1.0)
    return model, jp.find_limit_cycle(model)
