"""Numerical precision.

jaxphase needs float64: a phase accurate to 1e-6 rad after tens of periods of integration, Newton
shooting to 1e-11 and Floquet multipliers of order 1e-4 are out of reach in float32 (it caps phase
accuracy near 1e-5). Importing jaxphase therefore turns on ``jax_enable_x64``, as if you had
called ``jax.config.update("jax_enable_x64", True)`` yourself. Set the environment variable
``JAXPHASE_ENABLE_X64=0`` before the import to keep JAX's float32 default (at your own risk).
"""

import os

import jax

if os.environ.get("JAXPHASE_ENABLE_X64", "1") != "0":
    jax.config.update("jax_enable_x64", True)
