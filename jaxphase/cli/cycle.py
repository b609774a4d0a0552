"""``jaxphase cycle``: period, frequency and Floquet multipliers of a model's limit cycle."""


def add_parser(sub):
    from ._common import add_model_args

    p = sub.add_parser("cycle", help="find the limit cycle: period, omega, Floquet multipliers")
    add_model_args(p)
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def cycle_report(model, cycle) -> dict:
    return {
        "model": type(model).__name__,
        "parameters": {k: v for k, v in model.parameters().items() if isinstance(v, float)},
        "period": float(cycle.period),
        "omega": float(cycle.omega),
        "y0": [float(v) for v in cycle.y0],
        "floquet_multipliers": [complex(v) for v in cycle.floquet_multipliers],
        "closure_error": float(cycle.closure_error),
    }


def run(args):
    import jaxphase as jp

    from ._common import dump_json, model_from_args

    model = model_from_args(args)
    report = getattr(model, "cycle_report", None)
    if report is not None:  # models with extra cycle quantities (e.g. stick fraction)
        out = report()
    else:
        out = cycle_report(model, jp.find_limit_cycle(model))
    if args.json:
        print(dump_json(out))
    else:
        for k, v in out.items():
            print(f"{k:20s} {v}")
    return 0
