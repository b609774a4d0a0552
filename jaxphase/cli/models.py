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
    p.set_defaults(func=run)


def run(args):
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
