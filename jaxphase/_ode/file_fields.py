"""The fields every model read from an .ode file holds besides its kind's (`_ODEFileFields`):
a leaf module, so that the kinds' file classes (delay, map, reset, Volterra) and
`jaxphase._ode.model` (whose `load_ode` imports them) share it without an import circle."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp


# Not abstract nor final (house style's rule for Modules): a mixin, the first base of every
# file class, so that its methods win over the kind's (``parameters``) and its fields come
# after the kind's. Its dataclass ``__init__`` is never used: a file class calls its kind's
# ``__init__`` by name (``super()`` would reach this one's), then `_init_file`.
class _ODEFileFields(eqx.Module):
    """What a model read from an .ode file holds besides its kind's fields (the attributes of
    `ODEFileOscillator`), and the methods on them; the kind provides ``params``."""

    source: str = eqx.field(static=True)
    aux_names: tuple[str, ...] = eqx.field(static=True)
    aux_function: object = eqx.field(static=True)
    options: tuple[tuple[str, str], ...] = eqx.field(static=True)
    sets: tuple[str, ...] = eqx.field(static=True)
    notes: tuple[str, ...] = eqx.field(static=True)
    explicit_time: bool = eqx.field(static=True)

    def _init_file(self, source, aux_names, aux_function, options, sets, notes, explicit_time):
        self.source = source
        self.aux_names = tuple(aux_names)
        self.aux_function = aux_function
        self.options = tuple(options)
        self.sets = tuple(sets)
        self.notes = tuple(notes)
        self.explicit_time = bool(explicit_time)

    @property
    def xpp_method(self) -> str:
        """XPPAUT's integration method for the file (``@ meth=``, read by its first letter as
        XPPAUT does; ``"rungekutta"``, XPPAUT's default, without one). Informational: jaxphase
        chooses its own solvers."""
        return dict(self.options).get("meth", "rungekutta")

    def aux(self, t, y) -> dict:
        """The file's ``aux`` outputs at time ``t`` (a map's: the iteration count) and state
        ``y`` (shape ``(..., n)``; batch axes allowed), as ``{name: array}``."""
        if self.aux_function is None:
            return {}
        return self.aux_function(t, jnp.asarray(y, dtype=float), self.params)

    def parameters(self) -> dict:
        """The file's parameters by name, as floats where concrete."""
        return {
            k: float(v) if not isinstance(v, jax.core.Tracer) else v for k, v in self.params.items()
        }
