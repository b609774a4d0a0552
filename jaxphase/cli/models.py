"""``jaxphase models``: the built-in models and their parameters."""

import dataclasses


def add_parser(sub):
    p = sub.add_parser("models", help="list the built-in models and their parameters")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args):
    from .._models.registry import MODELS
    from ._common import dump_json

    rows = {}
    for name, cls in sorted(MODELS.items()):
        model = cls()
        params = {
            f.name: v
            for f, v in ((f, getattr(model, f.name)) for f in dataclasses.fields(model))
            if getattr(v, "ndim", None) == 0
        }
        rows[name] = {
            "class": cls.__name__,
            "states": list(model.state_names),
            "parameters": {k: float(v) for k, v in params.items()},
            "summary": (cls.__doc__ or "").strip().splitlines()[0],
        }
    if args.json:
        print(dump_json(rows))
        return 0
    for name, r in rows.items():
        ps = ", ".join(f"{k}={v:g}" for k, v in r["parameters"].items())
        print(f"{name:18s} {r['class']:16s} states ({', '.join(r['states'])})  {ps}")
        print(f"{'':18s} {r['summary']}")
    return 0
