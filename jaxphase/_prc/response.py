"""`phase_response`: the one entry point of the infinitesimal PRC methods (strategies in
base.py, adjoint.py, autodiff.py, direct.py), above them in the import graph."""

from __future__ import annotations

import jax
from jaxtyping import PyTree

from .._cycle.result import LimitCycle
from .._models.base import AbstractOscillator
from .._sharding import DevicesLike, resolve_devices
from .adjoint import AdjointPRC
from .base import PRC, AbstractPRCMethod, _phase_response


def phase_response(
    model: AbstractOscillator,
    cycle: LimitCycle,
    *,
    method: AbstractPRCMethod | None = None,
    num_points: int = 256,
    args: PyTree = None,
    devices: DevicesLike = None,
) -> PRC:
    """The infinitesimal phase response curve of ``model``'s limit cycle.

    ``Z(theta)`` is in radians of phase per unit state perturbation, ``theta`` in [0, 2 pi) with
    phase zero at ``cycle.y0`` (by default the maximum of the first state component), and
    ``Z . F = omega`` on the cycle: ``d theta/dt = omega + Z(theta) . p(t)`` (paper Eq. 2).

    Methods (strategy objects):

    - `AdjointPRC` (default): the adjoint (Malkin) equation ``dZ/dt = -J^T Z`` integrated
      backward along the cycle from the left Floquet vector (Ermentrout 1996; Brown, Moehlis &
      Holmes 2004).
    - `AutodiffPRC`: the left Floquet eigenvector of the monodromy matrix started at each phase,
      by forward-mode autodiff through the solver, or the autodiff gradient of the asymptotic
      phase after a number of periods.
    - `DirectPRC`: kicks of finite amplitude and the shift of the following peak times, as
      XPPAUT's PRC tool does (the paper's Fig. 6b); accurate to O(amplitude).

    The result is differentiable with respect to the model's parameters (``jax.grad`` through
    `find_limit_cycle` and the adjoint solve).

    Arguments:
        model: the oscillator.
        cycle: its `LimitCycle` (from `find_limit_cycle`).
        method: an `AbstractPRCMethod` (default `AdjointPRC()`).
        num_points: number of phases ``2 pi j / num_points`` (>= 4).
        args: passed to ``model.vector_field``.
        devices: ``"all"`` or a list of devices to shard the phases across, for the methods
            that treat each phase on its own (`AutodiffPRC`: bit-for-bit the one-device result;
            `DirectPRC`: each device's phases share one adaptive step, so results agree with
            one device to the solver tolerance). `AdjointPRC` is one backward integration along
            the cycle, with nothing to shard: ``ValueError``.

    Returns:
        A `PRC` with ``theta``, ``Z`` (num_points, n), an ``evaluate(theta)`` interpolant and a
        per-phase ``status``.

    Example:
        >>> model = jp.StuartLandau(omega=1.0, c=0.5); cycle = jp.find_limit_cycle(model)
        >>> prc = jp.phase_response(model, cycle, num_points=64)
        >>> prc.Z[0]   # (-c, 1) at phase zero, z = 1
    """
    # The model kind's own kernel (see AbstractOscillator._phase_response); NotImplemented for
    # the PRC methods below.
    own = model._phase_response(
        cycle, method=method, num_points=num_points, args=args, devices=devices
    )
    if own is not NotImplemented:
        return own
    method = AdjointPRC() if method is None else method
    if not isinstance(method, AbstractPRCMethod):
        raise ValueError(f"method must be an AbstractPRCMethod (e.g. AdjointPRC()), got {method!r}")
    if not isinstance(cycle, LimitCycle):
        raise ValueError(f"cycle must be a LimitCycle, got {type(cycle).__name__}")
    if cycle.states.shape[1] != model.n:
        raise ValueError(f"cycle has {cycle.states.shape[1]} states but the model has {model.n}")
    if int(num_points) != num_points or num_points < 4:
        raise ValueError(f"num_points must be an integer >= 4, got {num_points}")
    status = cycle.status
    if not isinstance(status, jax.core.Tracer) and int(status) != 0:
        raise ValueError(f"cycle.status is {int(status)} (not SUCCESS): no stable cycle to respond")
    method = method.resolve(model, cycle)
    place = resolve_devices(devices)
    if place is not None and not method.phase_parallel:
        raise ValueError(
            f"{method.name} computes all phases in one integration along the cycle; devices= "
            "shards methods that treat phases independently (AutodiffPRC, DirectPRC)"
        )
    return _phase_response(model, cycle, method, int(num_points), args, place)
