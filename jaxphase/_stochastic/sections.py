"""Poincaré sections for noisy trajectories: where a return is counted.

A section is a scalar function ``g`` of the oscillator state (the first ``dim`` components of
the extended state) whose *upward* zero crossings are the events. Noise makes a trajectory
cross a section back and forth many times within one passage; a crossing counts only once the
trajectory has made a global loop, i.e. has gone back to ``g < -rearm`` since the last counted
crossing (hysteresis, as in Schwabedal & Pikovsky, PRL 110, 204102 (2013)). Crossing times and
points are linearly interpolated within the step where ``g`` changes sign (error O(dt^2) for the
deterministic part), not rounded to the step.
"""

from __future__ import annotations

import abc
from collections.abc import Callable
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

from .._models.base import check_param, param


class AbstractSection(eqx.Module):
    """A section: events are upward zero crossings of ``g(y)`` where ``admissible(y)``.

    Two counting rules (``winding`` class flag): hysteresis (default: after a counted
    crossing, ``g`` must go below ``-rearm`` before the next one counts), or, for angle-like
    sections crossed both ways on the same curve, net winding (upward crossings +1, downward
    -1; an event is counted when the net count reaches a new maximum: the first passage of the
    unwrapped angle through the next turn, which stays right when noise makes the trajectory
    loop backwards).
    """

    name: eqx.AbstractVar[str]
    rearm: eqx.AbstractVar[Float[Array, ""]]
    winding: ClassVar[bool] = False

    @abc.abstractmethod
    def g(self, y: Float[Array, " dim"]) -> Float[Array, ""]:
        """Signed distance-like function; events are its upward zero crossings."""

    def admissible(self, y: Float[Array, " dim"]) -> Array:
        """Whether a crossing at ``y`` counts (e.g. restrict a line to a half-line)."""
        return jnp.asarray(True)

    def is_jump(self, g_old, g_new) -> Array:
        """Whether a sign change of ``g`` is a discontinuity of ``g`` rather than a crossing
        (angle-like sections wrap from +pi to -pi)."""
        return jnp.zeros(jnp.shape(g_new), bool)


class LinearSection(AbstractSection):
    """The hyperplane ``normal . y = offset`` crossed in the direction of ``direction * normal``,
    optionally restricted to the half-space ``where_normal . y > where_offset``.

    Arguments:
        normal: the plane normal, shape ``(dim,)``.
        offset: the plane offset.
        direction: ``+1`` counts crossings along ``+normal``, ``-1`` along ``-normal``.
        where: optional ``(where_normal, where_offset)``: crossings count only where
            ``where_normal . y > where_offset``.
        rearm: hysteresis (state units): after a counted crossing the trajectory must reach
            ``direction * (normal . y - offset) < -rearm`` before the next one counts.
        name: a label.

    Example:
        >>> sigma1 = jp.LinearSection([1.0, 0.0], 0.0, name="x = 0")   # x increasing through 0
    """

    normal: Float[Array, " dim"]
    offset: Float[Array, ""]
    direction: float = eqx.field(static=True)
    where_normal: Float[Array, " dim"] | None
    where_offset: Float[Array, ""]
    rearm: Float[Array, ""]
    name: str = eqx.field(static=True)

    def __init__(
        self,
        normal: ArrayLike,
        offset: ArrayLike = 0.0,
        *,
        direction: float = 1.0,
        where=None,
        rearm: ArrayLike = 0.5,
        name: str = "section",
    ):
        self.normal = param(normal)
        if self.normal.ndim != 1 or not np.any(np.asarray(self.normal) != 0):
            raise ValueError(f"normal must be a non-zero vector, got {normal}")
        self.offset = param(offset)
        if direction not in (1, -1, 1.0, -1.0):
            raise ValueError(f"direction must be +1 or -1, got {direction}")
        self.direction = float(direction)
        if where is None:
            self.where_normal, self.where_offset = None, param(0.0)
        else:
            self.where_normal, self.where_offset = param(where[0]), param(where[1])
        self.rearm = param(rearm)
        check_param("rearm", self.rearm, lambda v: v > 0, "> 0 (a hysteresis distance)")
        self.name = name

    def g(self, y):
        return self.direction * (jnp.dot(self.normal, y[: self.normal.shape[0]]) - self.offset)

    def admissible(self, y):
        if self.where_normal is None:
            return jnp.asarray(True)
        return jnp.dot(self.where_normal, y[: self.where_normal.shape[0]]) > self.where_offset


class FunctionSection(AbstractSection):
    """A user-defined section: upward zero crossings of ``fn(y)`` (``y`` the oscillator state).

    Example:
        >>> circle_exit = jp.FunctionSection(lambda y: y[0] ** 2 + y[1] ** 2 - 4.0, rearm=0.5)
    """

    fn: Callable = eqx.field(static=True)
    rearm: Float[Array, ""]
    name: str = eqx.field(static=True)

    def __init__(self, fn: Callable, *, rearm: ArrayLike = 0.5, name: str = "section"):
        if not callable(fn):
            raise ValueError(f"fn must be callable, got {fn!r}")
        self.fn = fn
        self.rearm = param(rearm)
        check_param("rearm", self.rearm, lambda v: v > 0, "> 0 (a hysteresis distance)")
        self.name = name

    def g(self, y):
        return jnp.asarray(self.fn(y), dtype=float)


def paper_sections(rearm: float = 0.5) -> tuple[LinearSection, LinearSection, LinearSection]:
    """The paper's three sections for the Van der Pol oscillator (its Sec. 3.2, Fig. 7), with
    the crossing direction of the (clockwise) flow in the ``(x, v)`` plane:

    - ``Sigma1``: ``x = 0`` crossed with ``x`` increasing (the upper, ``v > 0``, branch; the
      paper does not say which of the two crossings; this one);
    - ``Sigma2``: ``v = 0`` crossed with ``v`` decreasing, i.e. at the maxima of ``x`` (the
      cycle's phase zero in jaxphase);
    - ``Sigma3``: ``x + v = 0.1`` with ``v > 0`` (the paper's condition), crossed with ``x + v``
      increasing, the direction of the flow there.
    """
    return (
        LinearSection([1.0, 0.0], 0.0, direction=1, rearm=rearm, name="Sigma1: x = 0"),
        LinearSection([0.0, 1.0], 0.0, direction=-1, rearm=rearm, name="Sigma2: x' = 0"),
        LinearSection(
            [1.0, 1.0],
            0.1,
            direction=1,
            where=([0.0, 1.0], 0.0),
            rearm=rearm,
            name="Sigma3: x + x' = 0.1, x' > 0",
        ),
    )
