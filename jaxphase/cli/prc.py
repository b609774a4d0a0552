"""``jaxphase prc``: the infinitesimal PRC of a model, written to disk as a figure and data."""

import os
import sys

from ._spec import PRC_METHODS as METHODS


def add_parser(sub):
    from ._args import int_in, positive_float
    from ._common import add_cycle_args, add_model_args

    p = sub.add_parser(
        "prc",
        help="phase response curve (adjoint, autodiff or direct method): PNG + JSON/CSV",
        description="Compute the infinitesimal phase response curve Z(theta) (rad per unit "
        "state; phase zero at the maximum of the first state, or just after the reset for a model "
        "with resets) and write prc.png (Fig. 6b style), "
        "prc.csv (theta, Z components, status) and prc.json (the same plus the cycle's period, "
        "omega, the normalisation residual and the settings) to --out. An .ode file with wiener "
        "noise: the PRC of its deterministic part (noise off); a map or a one-variable flow on "
        "the line is refused (no asymptotic phase; docs/cli.md).",
    )
    add_model_args(p)
    add_cycle_args(p)
    p.add_argument(
        "--method",
        choices=METHODS,
        default="adjoint",
        help="adjoint (default), autodiff (left Floquet vector by jacfwd) or direct "
        "(kick + peak-time shift, as XPPAUT)",
    )
    p.add_argument(
        "--num-points",
        type=int_in(4, 100_000),
        default=256,
        help="number of phases, in [4, 100000] (default 256)",
    )
    p.add_argument(
        "--amplitude",
        type=positive_float,
        default=1e-4,
        help="direct method: kick size in state units, > 0 (default 1e-4)",
    )
    p.add_argument(
        "--cycles",
        type=int_in(1),
        default=3,
        help="direct method: peaks to wait after the kick, >= 1 (default 3; XPPAUT uses 1). "
        "Its memory grows with cycles x num-points: a run that cannot fit is refused",
    )
    p.add_argument(
        "--compare",
        action="store_true",
        help="overlay the other two methods on the figure and report the largest |Z| "
        "difference to each as max_abs_difference_to (a key present only with --compare)",
    )
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=run, check=check)
    return p


def check(args):
    """The arguments alone, before JAX is imported: the model, the method's limits, the
    memory of a direct PRC for a built-in model (an .ode file's is checked once it is read),
    and --out."""
    from . import CLIError
    from ._common import check_model_args, check_out_folder, model_states
    from ._spec import FORCED, HYBRID

    check_model_args(args)
    if args.model in FORCED:
        raise CLIError(_FORCED.format(model=args.model))
    if args.model in HYBRID and (
        dict(p.partition("=")[::2] for p in args.param).get("mode", "event") != "event"
        or args.method != "adjoint"
        or args.compare
    ):
        raise CLIError(_HYBRID)
    n = model_states(args)
    if n is not None:
        _check_direct_memory(args, n)
    check_out_folder(args.out, ("prc.png", "prc.csv", "prc.json"))


_FORCED = (
    "{model} is a forced oscillator: its response is locked to the forcing, so it "
    "has no autonomous phase response curve; see jp.reset_response (docs/soft-impact.md)"
)
_NOISE_OFF = "off: the PRC of the deterministic part of a model with wiener noise"
_HYBRID = (
    "belt-friction: the PRC is the hybrid adjoint with saltation of the event model; "
    "use --param mode=event --method adjoint (without --compare). The smoothed mode is "
    "stiff and its PRC is compared with the hybrid one in docs/stick-slip.md"
)


def _check_direct_memory(args, n: int) -> None:
    """The direct method saves every kicked trajectory densely over ``cycles + 1.5`` periods:
    refuse what cannot fit (`jaxphase.cli._resources.direct_prc_bytes`)."""
    from ._resources import check_fits, direct_prc_bytes

    if args.method == "direct" or args.compare:
        check_fits(
            f"the direct PRC with --cycles {args.cycles} and --num-points {args.num_points} "
            f"({n} states)",
            direct_prc_bytes(n, args.num_points, args.cycles),
            "Use fewer --cycles or --num-points.",
        )


def prefetch_prc(model, num_points: int) -> None:
    """Trace and compile the default PRC program (`AdjointPRC` on a cycle of
    `find_limit_cycle`'s default sampling) in a background thread while the cycle is found: it
    needs only the cycle's shapes (`jaxphase._aot` prefetch; a cold ``jaxphase prc`` then does
    not wait for it after the cycle)."""
    import inspect

    import jax
    import numpy as np

    import jaxphase as jp

    from .._cycle.find import _PREFETCH_MAX_N, find_limit_cycle
    from .._cycle.shooting import _cycle_shapes
    from .._prc.base import _phase_response

    if model.n > _PREFETCH_MAX_N or not hasattr(_phase_response, "prefetch"):
        return
    # find_limit_cycle's own default (the function itself, not the name a caller may replace).
    samples = inspect.signature(find_limit_cycle).parameters["num_points"].default
    # The cycle as the shooting kernel returns it: jax arrays of these dtypes, not weak-typed
    # (numpy zeros put on the device: no small eager programs to compile).
    like = jax.tree_util.tree_map(
        lambda s: jax.device_put(np.zeros(s.shape, s.dtype)), _cycle_shapes(model.n, samples)
    )
    _phase_response.prefetch(model, like, jp.AdjointPRC(), int(num_points), None, None)


def _method(name, args):
    import jaxphase as jp

    if name == "adjoint":
        return jp.AdjointPRC()
    if name == "autodiff":
        return jp.AutodiffPRC()
    return jp.DirectPRC(amplitude=args.amplitude, cycles=args.cycles)


def run(args):
    import json

    import numpy as np

    import jaxphase as jp

    from .._files import save_csv, write_text
    from . import CLIError, _preload, _progress
    from ._common import (
        deterministic_part,
        dump_json,
        find_cycle,
        model_from_args,
        model_text,
        refuse_map,
        to_jsonable,
    )

    loaded = model_from_args(args)
    model = deterministic_part(loaded, args, "the PRC")
    refuse_map(model, args, "it has no phase response curve (a map has no asymptotic phase)")
    # What differs between kinds is in the verbs' hooks; the CLI asks the kind only for what
    # it cannot do (forced: no autonomous PRC) and for the hybrid model's own settings.
    if model.kind == "forced":
        raise CLIError(_FORCED.format(model=args.model))
    if model.kind == "hybrid":  # the belt in event mode (check() refused the smoothed one)
        if args.method != "adjoint" or args.compare:
            raise CLIError(_HYBRID)
        _progress.say(
            f"finding the hybrid cycle and PRC of {model_text(args)} ({_progress.COMPILES})"
        )
        cycle, prc = _hybrid_prc(model, args.num_points)
    else:
        _check_direct_memory(args, model.n)  # (an .ode file's state count is known now)
        if args.method == "adjoint":
            prefetch_prc(model, args.num_points)
        cycle = find_cycle(model, args)
        _progress.say(
            f"computing the PRC ({args.method} method, {args.num_points} phases; "
            f"{_progress.COMPILES})"
        )
        prc = jp.phase_response(
            model, cycle, method=_method(args.method, args), num_points=args.num_points
        )
    others, diffs = [], {}
    if args.compare:
        for name in METHODS:
            if name != args.method:
                _progress.say(f"computing the PRC by the {name} method, to compare")
                o = jp.phase_response(
                    model, cycle, method=_method(name, args), num_points=args.num_points
                )
                others.append(o)
                diffs[name] = float(np.nanmax(np.abs(np.asarray(o.Z) - np.asarray(prc.Z))))
    plot = _preload.plot()
    plot.prc_curve(
        prc,
        model,
        others=others,
        path=os.path.join(args.out, "prc.png"),
        title=f"{plot.model_name(model)}: PRC ({args.method})",
    )
    theta, Z, status = np.asarray(prc.theta), np.asarray(prc.Z), np.asarray(prc.status)
    header = ",".join(["theta_rad"] + [f"Z_{s}" for s in model.state_names] + ["status"])
    save_csv(
        os.path.join(args.out, "prc.csv"),
        np.column_stack([theta, Z, status]),
        delimiter=",",
        header=header,
        comments="",
        fmt="%.15g",
    )
    out = {
        "model": args.model,
        "parameters": {k: v for k, v in model.parameters().items() if isinstance(v, float)},
        "method": args.method,
        "settings": {
            "num_points": args.num_points,
            **(
                {"amplitude": args.amplitude, "cycles": args.cycles}
                if args.method == "direct"
                else {}
            ),
        },
        "period": float(cycle.period),
        "omega": 2 * np.pi / float(cycle.period),  # (on the host: no eager XLA division)
        "units": "Z in rad of phase per unit state; theta in rad, zero at the max of state 0",
        "normalisation_error": float(prc.normalisation_error),
        "status": prc.summary(),
        "theta": theta,
        "Z": Z,
        # Only with --compare: an empty {} would read as "compared, no differences".
        **({"max_abs_difference_to": diffs} if args.compare else {}),
        "files": ["prc.png", "prc.csv", "prc.json"],
        **({"noise": _NOISE_OFF} if model is not loaded else {}),
    }
    write_text(os.path.join(args.out, "prc.json"), dump_json(out))
    print(
        json.dumps(
            to_jsonable(
                {
                    "out": args.out,
                    "method": args.method,
                    "status": prc.summary(),
                    "normalisation_error": float(prc.normalisation_error),
                    **({"max_abs_difference_to": diffs} if args.compare else {}),
                }
            )
        )
    )
    ok = status == 0
    if not ok.any():
        raise RuntimeError(
            f"no phase succeeded ({prc.summary()}); the files were written, with NaN Z. "
            + _hint(args)
        )
    if not ok.all():
        print(
            f"jaxphase prc: warning: {int((~ok).sum())} of {ok.size} phases failed "
            f"({prc.summary()}); their Z is NaN. " + _hint(args),
            file=sys.stderr,
        )
    return 0


def _hint(args) -> str:
    if args.method == "direct":
        return "For the direct method try a smaller --amplitude or more --cycles."
    return "See docs/prc.md for the status codes."


def _hybrid_prc(model, num_points):
    """The event model's hybrid iPRC (adjoint + saltation) on a uniform phase grid: the verb
    `phase_response`, whose `PRC` is piecewise between the events and checks Z . F = omega at
    every phase."""
    import jaxphase as jp

    cyc = jp.find_limit_cycle(model, num_points=5000)
    prc = jp.phase_response(model, cyc, num_points=num_points)
    return cyc.as_limit_cycle(), prc
