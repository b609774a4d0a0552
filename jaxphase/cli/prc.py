"""``jaxphase prc``: the infinitesimal PRC of a model, written to disk as a figure and data."""

import os
import sys

METHODS = ("adjoint", "autodiff", "direct")


def add_parser(sub):
    from ._common import add_cycle_args, add_model_args

    p = sub.add_parser(
        "prc",
        help="phase response curve (adjoint, autodiff or direct method): PNG + JSON/CSV",
        description="Compute the infinitesimal phase response curve Z(theta) (rad per unit "
        "state; phase zero at the maximum of the first state) and write prc.png (Fig. 6b style), "
        "prc.csv (theta, Z components, status) and prc.json (the same plus the cycle's period, "
        "omega, the normalisation residual and the settings) to --out.",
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
    p.add_argument("--num-points", type=int, default=256, help="number of phases (default 256)")
    p.add_argument(
        "--amplitude",
        type=float,
        default=1e-4,
        help="direct method: kick size in state units (default 1e-4)",
    )
    p.add_argument(
        "--cycles",
        type=int,
        default=3,
        help="direct method: peaks to wait after the kick (default 3; XPPAUT uses 1)",
    )
    p.add_argument(
        "--compare",
        action="store_true",
        help="overlay the other two methods on the figure and report the largest |Z| "
        "difference to each as max_abs_difference_to (a key present only with --compare)",
    )
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=run)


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
    from jaxphase import plot

    from .._files import save_csv, write_text
    from . import CLIError
    from ._common import (
        check_out_folder,
        dump_json,
        find_cycle,
        model_from_args,
        to_jsonable,
    )

    if not 4 <= args.num_points <= 100_000:
        raise CLIError(f"--num-points must be in [4, 100000], got {args.num_points}")
    if not args.amplitude > 0:
        raise CLIError(f"--amplitude must be > 0, got {args.amplitude}")
    if args.cycles < 1:
        raise CLIError(f"--cycles must be >= 1, got {args.cycles}")
    check_out_folder(args.out, ("prc.png", "prc.csv", "prc.json"))
    model = model_from_args(args)
    if isinstance(model, jp.AbstractForcedOscillator):
        raise CLIError(
            f"{args.model} is a forced oscillator: its response is locked to the forcing, so it "
            "has no autonomous phase response curve; see jp.reset_response (docs/soft-impact.md)"
        )
    if isinstance(model, jp.BeltFriction):
        if model.mode != "event" or args.method != "adjoint" or args.compare:
            raise CLIError(
                "belt-friction: the PRC is the hybrid adjoint with saltation of the event model; "
                "use --param mode=event --method adjoint (without --compare). The smoothed mode is "
                "stiff and its PRC is compared with the hybrid one in docs/stick-slip.md"
            )
        cycle, prc = _hybrid_prc(model, args.num_points)
    else:
        cycle = find_cycle(model, args)
        prc = jp.phase_response(
            model, cycle, method=_method(args.method, args), num_points=args.num_points
        )
    others, diffs = [], {}
    if args.compare:
        for name in METHODS:
            if name != args.method:
                o = jp.phase_response(
                    model, cycle, method=_method(name, args), num_points=args.num_points
                )
                others.append(o)
                diffs[name] = float(np.nanmax(np.abs(np.asarray(o.Z) - np.asarray(prc.Z))))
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
        "omega": float(cycle.omega),
        "units": "Z in rad of phase per unit state; theta in rad, zero at the max of state 0",
        "normalisation_error": float(prc.normalisation_error),
        "status": prc.summary(),
        "theta": theta,
        "Z": Z,
        # Only with --compare: an empty {} would read as "compared, no differences".
        **({"max_abs_difference_to": diffs} if args.compare else {}),
        "files": ["prc.png", "prc.csv", "prc.json"],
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
    """The event model's hybrid iPRC (adjoint + saltation) on a uniform phase grid."""
    import jax.numpy as jnp

    import jaxphase as jp
    from jaxphase._interp import TWO_PI
    from jaxphase._prc.base import PRC

    cyc = jp.find_hybrid_cycle(model)
    theta = jnp.arange(num_points) * (TWO_PI / num_points)
    Z = cyc.prc(theta)
    # Z . F = omega on the cycle's own samples (F: the cycle's velocity, exact on the stick).
    dots = jnp.sum(cyc.Z * cyc.velocities, 1)
    resid = jnp.max(jnp.abs(dots - cyc.omega)) / cyc.omega
    dZ = (jnp.roll(Z, -1, axis=0) - jnp.roll(Z, 1, axis=0)) / (2 * TWO_PI / num_points)
    prc = PRC(
        theta=theta,
        Z=Z,
        dZ=dZ,
        omega=cyc.omega,
        status=jnp.zeros(num_points, dtype=int),
        normalisation_error=resid,
        method="hybrid adjoint + saltation",
    )
    return cyc.as_limit_cycle(), prc
