"""The first guess's period from samples (jaxphase/_cycle/guess.py): a lag that is a multiple of
the period is divided back (`_lag_divisor`), and a period-doubled orbit keeps its own period.

Synthetic samples, so the truth is known exactly: a slow periodic signal with a spike narrower
than the sample spacing (fieldnoy.ode's situation, where the best-matching crossings were 5 or
9 periods apart), and a period-2 orbit whose two loops differ by 5 % of the range.
"""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxphase._cycle.guess import _lag_divisor

T = 302.86
DT = 0.977  # fieldnoy's sample spacing: a window of 4000 time units in 4096 samples


def _spiky(t):
    # A slow sawtooth-like relaxation with a spike of width 0.05 (below DT) once per period.
    s = (t % T) / T
    spike = 1e5 * np.exp(-((((t % T) - 0.3 * T) / 0.05) ** 2))
    return np.stack([1 + spike, 300 * (1 - s) ** 2, 1500 * np.cos(2 * np.pi * s) + 2000], 1)


@pytest.mark.parametrize("k", [1, 2, 3, 5, 9])
def test_multiple_of_the_period_is_divided(k):
    t = np.arange(4096) * DT
    ys = jnp.asarray(_spiky(t))
    # The lag as the samples give it: k periods, to a fraction of a sample.
    lag = k * T + 0.3 * DT
    m = int(_lag_divisor(ys, DT, lag))
    assert m == k


def test_period_doubled_orbit_keeps_its_period():
    T2 = 10.0
    t = np.arange(4096) * (40 * T2 / 4096)
    dt = t[1]
    # Two loops per period 2 T2, the second 5 % larger in amplitude.
    phase = 2 * np.pi * t / T2
    amp = 1 + 0.05 * (np.floor(t / T2) % 2)
    ys = jnp.asarray(np.stack([amp * np.cos(phase), amp * np.sin(phase)], 1))
    assert int(_lag_divisor(ys, dt, 2 * T2)) == 1
    # The same lag is divided where the two loops are one.
    ys1 = jnp.asarray(np.stack([np.cos(phase), np.sin(phase)], 1))
    assert int(_lag_divisor(ys1, dt, 2 * T2)) == 2
