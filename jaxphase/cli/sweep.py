"""``jaxphase sweep``: limit cycles over a range of one parameter (continuation)."""

import os
import sys


def add_parser(sub):
    from ._args import finite_float, int_in
    from ._common import add_cycle_args, add_model_args

    p = sub.add_parser(
        "sweep",
        help="period, Floquet multipliers and PRC extremes over a parameter range: PNG + CSV/JSON",
        description="Continuation over one model parameter: the limit cycle at every value, each "
        "warm-started from its neighbour's cycle (a smooth model: Newton shootings in one "
        "compiled call; a reset, hybrid, forced, map or delay model: its own find_limit_cycle "
        "kernel, value after value). Writes sweep.png (period in model time units, or iterates "
        "for a map; |slowest non-trivial multiplier|; max and min of the iPRC in rad per unit "
        "state), sweep.csv (one row per value) and sweep.json (the same plus the model and "
        "settings) to --out. An .ode file with wiener noise: its deterministic part; "
        "docs/cli.md.",
    )
    add_model_args(p)
    add_cycle_args(p)
    p.add_argument("--name", required=True, help="the parameter to sweep, e.g. mu")
    p.add_argument(
        "--range",
        type=finite_float,
        nargs=2,
        required=True,
        metavar=("LO", "HI"),
        help="the parameter range, LO < HI",
    )
    p.add_argument(
        "--num",
        type=int_in(2, 10_000),
        default=30,
        help="number of values, in [2, 10000] (default 30)",
    )
    p.add_argument(
        "--geometric",
        action="store_true",
        help="geometric spacing (for ranges over decades, e.g. mu in [0.1, 10])",
    )
    p.add_argument(
        "--component", type=int_in(0), default=0, help="iPRC component to report (default 0)"
    )
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=run, check=check)
    return p


def check(args):
    """The arguments alone, before JAX is imported (a built-in model's parameter names and
    state count are known; an .ode file's are checked once it is read)."""
    from . import CLIError
    from ._common import check_model_args, check_out_folder, check_range, model_states
    from ._spec import MODELS, closest

    check_model_args(args)
    check_range("--range", args.range)
    lo, hi = args.range
    if args.geometric and lo <= 0:
        raise CLIError(f"--geometric needs LO > 0, got {lo:g}")
    n = model_states(args)
    if n is not None:
        known = list(MODELS[args.model]["params"])
        if args.name not in known:
            raise CLIError(
                f"--name {args.name!r} is not a numeric parameter of {args.model}; it has "
                f"{sorted(known)}" + closest(args.name, known)
            )
        if args.component >= n:
            raise CLIError(f"--component must be in [0, {n}), got {args.component}")
    check_out_folder(args.out, ("sweep.png", "sweep.csv", "sweep.json"))


def run(args):
    import json

    import numpy as np

    import jaxphase as jp

    from .._files import save_csv, write_text
    from . import CLIError, _preload, _progress
    from ._common import (
        cycle_settings,
        deterministic_part,
        dump_json,
        model_from_args,
        model_label,
        model_text,
        numeric_fields,
        refuse_one_state,
        to_jsonable,
    )
    from ._spec import closest

    lo, hi = args.range
    model = deterministic_part(model_from_args(args), args, "the cycles")
    if model.kind == "smooth":  # a flow on the line: the verbs' refusal
        refuse_one_state(model, args, "a sweep")
    # Every other kind is swept by jp.cycle_sweep too (continuation over its own
    # find_limit_cycle kernel; a Volterra model's refusal is the verb's one-line ValueError).
    from .._sweep import _dict_params, _parameter_keys

    try:  # a model class's scalar fields; a loaded .ode file's parameters (any case)
        _parameter_keys(model, (args.name,))
    except ValueError:
        params = _dict_params(model)
        known = numeric_fields(model) if params is None else list(params)
        raise CLIError(
            f"--name {args.name!r} is not a numeric parameter of {args.model}; it has "
            f"{sorted(known)}" + closest(args.name, known)
        ) from None
    if not 0 <= args.component < model.n:
        raise CLIError(f"--component must be in [0, {model.n}), got {args.component}")
    values = np.geomspace(lo, hi, args.num) if args.geometric else np.linspace(lo, hi, args.num)
    how = "in one compiled call" if model.kind == "smooth" else "value after value"
    what = "the cycle of the map" if model.kind == "map" else "the limit cycle of"
    _progress.say(
        f"following {what} {model_text(args)} over {args.num} values of {args.name} {how} "
        f"({_progress.COMPILES})"
    )
    sw = jp.cycle_sweep(model, args.name, values, **cycle_settings(args))
    plot = _preload.plot()
    plot.cycle_sweep_plot(
        sw, component=args.component, log=args.geometric, path=os.path.join(args.out, "sweep.png")
    )
    status = np.asarray(sw.status)
    # The kind's own reading: a flow's trivial multiplier left out, a map's kept; NaN where
    # there is no other (a one-state reset model) or none is computed (a delay cycle).
    slow = np.asarray(sw.slowest_multiplier())
    ext = sw.prc_extrema()
    ok = status == 0
    period = np.where(ok, np.asarray(sw.period), np.nan)
    cols = {
        args.name: values,
        "period": period,
        "slowest_multiplier_modulus": np.where(ok, slow, np.nan),
        f"Z{args.component}_max": np.where(ok, np.asarray(ext["max"])[:, args.component], np.nan),
        f"Z{args.component}_min": np.where(ok, np.asarray(ext["min"])[:, args.component], np.nan),
        "status": status,
    }
    save_csv(
        os.path.join(args.out, "sweep.csv"),
        np.column_stack(list(cols.values())),
        delimiter=",",
        header=",".join(cols),
        comments="",
        fmt="%.15g",
    )
    summary = {
        "model": args.model,
        "label": model_label(model),
        "parameter": args.name,
        "values": values,
        "spacing": "geometric" if args.geometric else "linear",
        "kind": model.kind,
        "status": sw.summary(),
        "columns": {k: v for k, v in cols.items() if k != args.name},
        "units": (
            "period in iterates (a map); no Z"
            if model.kind == "map"
            else "period in model time units; Z in rad of phase per unit state"
        ),
        "files": ["sweep.png", "sweep.csv", "sweep.json"],
    }
    write_text(os.path.join(args.out, "sweep.json"), dump_json(summary))
    print(json.dumps(to_jsonable({"out": args.out, "status": summary["status"]})))
    if not ok.any():
        raise RuntimeError(f"no value converged ({summary['status']}); the files were written")
    if not ok.all():
        print(
            f"jaxphase sweep: warning: {int((~ok).sum())} of {ok.size} values failed "
            f"({summary['status']}); their rows are NaN",
            file=sys.stderr,
        )
    return 0
