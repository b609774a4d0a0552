"""Argument helpers shared by subcommands."""

from __future__ import annotations

import json

import numpy as np

from .._models.registry import MODELS, make_model


def add_model_args(parser, default: str | None = "van-der-pol") -> None:
    parser.add_argument(
        "--model",
        default=default,
        required=default is None,
        help=f"model name ({', '.join(sorted(MODELS))}); default {default}",
    )
    parser.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="K=V",
        help="model parameter, e.g. --param mu=2.0 (repeatable)",
    )


def parse_params(pairs: list[str]) -> dict:
    from . import CLIError

    out = {}
    for p in pairs:
        if "=" not in p:
            raise CLIError(f"--param expects K=V, got {p!r}")
        k, v = p.split("=", 1)
        k = k.strip()
        try:
            out[k] = float(v)
        except ValueError:
            out[k] = v.strip()
    return out


def model_from_args(args):
    from . import CLIError

    if args.model not in MODELS:
        raise CLIError(f"unknown model {args.model!r}; run 'jaxphase models' for the list")
    return make_model(args.model, **parse_params(args.param))


def to_jsonable(x):
    if isinstance(x, dict):
        return {k: to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    a = np.asarray(x)
    if np.iscomplexobj(a):
        if a.ndim == 0:
            return {"re": float(a.real), "im": float(a.imag)} if a.imag != 0 else float(a.real)
        return [to_jsonable(v) for v in a]
    if a.ndim == 0:
        v = a.item()
        return float(v) if isinstance(v, float) else v
    return a.tolist()


def dump_json(obj) -> str:
    return json.dumps(to_jsonable(obj), indent=2)
