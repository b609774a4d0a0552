"""``jaxphase cycle``: period, frequency and Floquet multipliers of a model's limit cycle."""


def add_parser(sub):
    from ._common import add_cycle_args, add_model_args

    p = sub.add_parser(
        "cycle",
        help="find the limit cycle: period, omega, Floquet multipliers",
        description="Find the model's stable limit cycle (transient, then Newton shooting) and "
        "print: period (model time units), omega = 2 pi / period (rad per time unit), y0 (the "
        "phase-zero state: the maximum of the first state; for a model with resets, such as an "
        ".ode file with a global event, the state just after the reset), the Floquet multipliers (the trivial "
        "one is 1; the cycle is stable when the others have modulus < 1) and closure_error "
        "(|phi_T(y0) - y0|, the shooting residual). belt-friction also prints the stick fraction "
        "and the landing/release points; soft-impact (forced) the response's period multiple. "
        "An .ode file with wiener noise: the cycle of its deterministic part (noise off). A map "
        "(x(t+1)= or @ meth=discrete): its cycle of k iterates (k, the points, the multipliers). "
        "Every report has the cycle's status by name (docs/conventions.md).",
    )
    add_model_args(p)
    add_cycle_args(p)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run, check=check)
    return p


def check(args):
    from ._common import check_model_args

    check_model_args(args)


def cycle_report(model, cycle) -> dict:
    """What ``jaxphase cycle`` prints for the cycle of any kind of model (``model.kind``): a
    flow's period, omega, phase-zero state and Floquet multipliers; a map's cycle of ``k``
    iterates (a `MapCycle`: its ``k`` points and multipliers, no omega nor trivial multiplier);
    the status by name in both."""
    import math

    import numpy as np

    out = {
        "model": type(model).__name__,
        "kind": model.kind,
        "parameters": {k: v for k, v in model.parameters().items() if isinstance(v, float)},
    }
    # numpy, not iteration over jax arrays (each would compile an unstack).
    multipliers = [complex(v) for v in np.asarray(cycle.floquet_multipliers)]
    if model.kind == "map":
        return {
            **out,
            "k": int(round(float(cycle.period))),
            "points": np.asarray(cycle.states).tolist(),
            "multipliers": multipliers,
            "status": cycle.status_name,
            "closure_error": float(cycle.closure_error),
        }
    return {
        **out,
        "period": float(cycle.period),
        "omega": 2 * math.pi / float(cycle.period),
        "y0": np.asarray(cycle.y0).tolist(),
        "floquet_multipliers": multipliers,
        "status": cycle.status_name,
        "closure_error": float(cycle.closure_error),
    }


def run(args):
    from . import _progress
    from ._common import (
        deterministic_part,
        dump_json,
        find_cycle,
        model_from_args,
        model_text,
    )

    loaded = model_from_args(args)
    model = deterministic_part(loaded, args, "the cycle")
    report = getattr(model, "cycle_report", None)
    if report is not None:  # models with extra cycle quantities (e.g. stick fraction)
        _progress.say(f"finding the cycle of {model_text(args)} ({_progress.COMPILES})")
        out = report()
    else:
        out = cycle_report(model, find_cycle(model, args))
    if model is not loaded:
        out["noise"] = "off: the deterministic part of a model with wiener noise"
    if args.json:
        print(dump_json(out))
    else:
        for k, v in out.items():
            print(f"{k:20s} {_text(v)}")
    return 0


def _text(v) -> str:
    """Human-readable values: complex numbers as a + bi, real ones without the + 0j."""
    if isinstance(v, complex):
        return f"{v.real:.10g}" if v.imag == 0 else f"{v.real:.10g}{v.imag:+.10g}i"
    if isinstance(v, list):
        return "[" + ", ".join(_text(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:.15g}"
    return str(v)
