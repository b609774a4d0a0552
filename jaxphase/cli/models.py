"""``jaxphase models``: the built-in models and their parameters."""


def add_parser(sub):
    p = sub.add_parser(
        "models",
        help="list the built-in models and their parameters",
        description="List the models that --model accepts (with their states, parameters and "
        "defaults) and the noisy models that `jaxphase return-times --model` accepts. Set "
        "parameters with --param K=V; belt-friction also takes mode=event|smooth.",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument(
        "--model",
        default=None,
        metavar="FILE.ode",
        help="describe an XPPAUT .ode file instead: its variables, parameters, aux outputs, "
        "sets and options (with --param K=V / set=NAME applied)",
    )
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="K=V",
        help="with --model FILE.ode: a parameter value or set=NAME (repeatable)",
    )
    p.set_defaults(func=run)


def describe_ode(model) -> dict:
    """What `jaxphase models --model FILE.ode` prints: the loaded file's contents."""
    return {
        "file": model.source,
        "states": list(model.state_names),
        "initial": {k: float(v) for k, v in zip(model.state_names, model.default_y0)},
        "parameters": model.parameters(),
        "aux": list(model.aux_names),
        "sets": list(model.sets),
        "options": dict(model.options),
        "period_hint": float(model.period_hint),
        "notes": list(model.notes),
    }


def run(args):
    if args.model is not None:
        from . import CLIError
        from ._common import dump_json, is_ode_file, model_from_args

        if not is_ode_file(args.model):
            raise CLIError(
                f"--model takes an .ode file here, got {args.model!r}; "
                "'jaxphase models' lists the built-in models"
            )

        out = describe_ode(model_from_args(args))
        if args.json:
            print(dump_json(out))
        else:
            for k, v in out.items():
                if isinstance(v, dict):
                    v = ", ".join(
                        f"{a}={b:g}" if isinstance(b, float) else f"{a}={b}" for a, b in v.items()
                    )
                elif isinstance(v, list):
                    v = ", ".join(map(str, v))
                print(f"{k:12s} {v}")
        return 0
    from .._models.registry import MODELS
    from ._common import dump_json, numeric_fields

    rows = {}
    for name, cls in sorted(MODELS.items()):
        model = cls()
        params = {k: getattr(model, k) for k in numeric_fields(model)}
        rows[name] = {
            "class": cls.__name__,
            "states": list(model.state_names),
            "parameters": {k: float(v) for k, v in params.items()},
            "summary": (cls.__doc__ or "").strip().splitlines()[0],
        }
        if hasattr(model, "mode"):
            rows[name]["options"] = {"mode": ["event", "smooth"]}
    noisy = {}
    from .._stochastic.noise import NOISY_MODELS

    for name, make in sorted(NOISY_MODELS.items()):
        m = make()
        noisy[name] = {
            "class": type(m).__name__,
            "parameters": _noisy_parameters(make, m),
            "summary": ((make.__doc__ or type(m).__doc__ or "").strip().splitlines() or [""])[0],
            "command": f"jaxphase return-times --model {name}",
        }
    if args.json:
        print(dump_json({**rows, **noisy}))
        return 0
    for name, r in rows.items():
        ps = ", ".join(f"{k}={v:g}" for k, v in r["parameters"].items())
        if "options" in r:
            ps += ", mode=event|smooth"
        print(f"{name:18s} {r['class']:16s} states ({', '.join(r['states'])})  {ps}")
        print(f"{'':18s} {r['summary']}")
    print("\nnoisy models (jaxphase return-times --model):")
    for name, r in noisy.items():
        ps = ", ".join(f"{k}={v:g}" for k, v in r["parameters"].items())
        print(f"{name:18s} {r['class']:16s} {ps}")
        print(f"{'':18s} {r['summary']}")
    return 0


def _noisy_parameters(make, m) -> dict:
    import inspect

    from ._common import numeric_fields

    if not isinstance(make, type):  # a factory function: its keyword defaults
        sig = inspect.signature(make)
        return {
            k: float(p.default)
            for k, p in sig.parameters.items()
            if isinstance(p.default, (int, float)) and not isinstance(p.default, bool)
        }
    return {k: float(getattr(m, k)) for k in numeric_fields(m)}
