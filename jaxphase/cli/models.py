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
    p.set_defaults(func=run, check=check)
    return p


def check(args):
    from . import CLIError
    from ._common import check_model_args, is_ode_file

    if args.model is None:
        if args.param:
            raise CLIError("--param needs --model FILE.ode (the built-in models list their own)")
        return
    if not is_ode_file(args.model):
        raise CLIError(
            f"--model takes an .ode file here, got {args.model!r}; "
            "'jaxphase models' lists the built-in models"
        )
    check_model_args(args)


def describe_ode(model) -> dict:
    """What `jaxphase models --model FILE.ode` prints: the loaded file's contents and its kind
    (``model.kind``: smooth, reset, map; ``noisy`` for a file with ``wiener`` lines, whose
    deterministic part has a kind of its own)."""
    from .._stochastic.noise import AbstractNoisyOscillator

    noisy = isinstance(model, AbstractNoisyOscillator)
    det = model.oscillator if noisy else model
    kind = f"noisy (deterministic part: {det.kind})" if noisy else det.kind
    return {
        "file": model.source,
        "kind": kind,
        **({"wiener": list(model.wiener_names)} if noisy else {}),
        "states": list(model.state_names),
        "initial": {k: float(v) for k, v in zip(model.state_names, model.default_y0)},
        "parameters": model.parameters(),
        "aux": list(det.aux_names),
        "sets": list(model.sets),
        "options": dict(model.options),
        "period_hint": float(model.period_hint),
        "notes": list(model.notes),
    }


def run(args):
    if args.model is not None:
        from ._common import dump_json, model_from_args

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
    from .._models.registry import DESCRIPTIONS, MODELS, model_parameters
    from .._stochastic.noise import NOISY_MODELS
    from ._common import dump_json, numeric_fields

    rows = {}
    for name, cls in sorted(MODELS.items()):
        model = cls()
        params = {k: getattr(model, k) for k in numeric_fields(model)}
        rows[name] = {
            "class": type(model).__name__,
            "python": _python_name(cls),
            "states": list(model.state_names),
            "state_units": _state_units(model),
            "parameters": {k: float(v) for k, v in params.items()},
            "parameter_units": dict(getattr(model, "parameter_units", {})),
            "summary": DESCRIPTIONS.get(name) or _first_sentence(cls.__doc__),
        }
        options = {k: v for k, v in model_parameters(model).items() if isinstance(v, str)}
        if "mode" in options:
            rows[name]["options"] = {"mode": ["event", "smooth"]}
    noisy = {}
    for name, make in sorted(NOISY_MODELS.items()):
        m = make()
        noisy[name] = {
            "class": type(m).__name__,
            "python": _python_name(make),
            "states": list(m.state_names),
            "parameters": _noisy_parameters(make, m),
            "summary": _NOISY_DESCRIPTIONS.get(name)
            or _first_sentence(make.__doc__ or type(m).__doc__),
            "command": f"jaxphase return-times --model {name}",
        }
    if args.json:
        print(dump_json({**rows, **noisy}))
        return 0
    print(
        "Models for --model NAME (cycle, isochrons, prc, sweep); set parameters with --param K=V."
    )
    print("Units are the model's where it declares them; states without a unit are dimensionless.")
    print()
    widths = _widths({**rows, **noisy})
    _print_table(rows, widths)
    print()
    print("Noisy models for `jaxphase return-times --model NAME`:")
    print()
    _print_table(noisy, widths)
    return 0


#: Plain-text lines for the noisy models (their docstrings carry LaTeX).
_NOISY_DESCRIPTIONS = {
    "noisy-van-der-pol": "The paper's Van der Pol driven by Ornstein-Uhlenbeck noise (Eq. 4)",
    "noisy-stuart-landau": "Stuart-Landau with isotropic white noise; exact mean period",
}


def _python_name(make) -> str:
    """How to build the model in Python, e.g. ``jp.MorrisLecar.type_I``."""
    return "jp." + getattr(make, "__qualname__", getattr(make, "__name__", repr(make)))


def _state_units(model) -> list | None:
    units = getattr(model, "state_units", None)
    return list(units) if units is not None else None


def _first_sentence(doc: str | None) -> str:
    """The docstring's first sentence, without RST/LaTeX markup (a fallback for models
    registered without a description)."""
    import re

    text = " ".join((doc or "").strip().split("\n\n")[0].split())
    text = re.sub(r"\$[^$]*\$", "", text).replace("``", "").replace("`", "")
    text = re.split(r"(?<=[.:])\s", text)[0].rstrip(" .:,")
    return re.sub(r"\s+([,.)])", r"\1", text)


def _with_unit(name: str, unit: str | None) -> str:
    return f"{name} [{unit}]" if unit and unit != "1" else name


_HEAD = ("model", "python", "states", "description")


def _columns(rows: dict) -> list[tuple]:
    out = []
    for name, r in rows.items():
        units = r.get("state_units") or [None] * len(r["states"])
        states = ", ".join(_with_unit(s, u) for s, u in zip(r["states"], units))
        out.append((name, r["python"], states, r["summary"], r))
    return out


def _widths(rows: dict) -> list[int]:
    lines = _columns(rows)
    return [max(len(_HEAD[i]), *(len(ln[i]) for ln in lines)) for i in range(3)]


def _print_table(rows: dict, w: list[int]) -> None:
    """``model  python  states  description`` columns (widths ``w``), then each model's
    parameters (with defaults and units) wrapped under its row: plain text, aligned."""
    import shutil
    import textwrap

    width = max(80, min(shutil.get_terminal_size((100, 24)).columns, 120))
    lines = _columns(rows)
    head = _HEAD
    print(f"{head[0]:{w[0]}}  {head[1]:{w[1]}}  {head[2]:{w[2]}}  {head[3]}")
    print(f"{'-' * w[0]}  {'-' * w[1]}  {'-' * w[2]}  {'-' * len(head[3])}")
    indent = " " * (w[0] + 2)
    for name, py, states, summary, r in lines:
        print(f"{name:{w[0]}}  {py:{w[1]}}  {states:{w[2]}}  {summary}")
        pu = r.get("parameter_units", {})
        ps = [
            # A no-break space keeps a value and its unit on one line when wrapped.
            f"{k}={v:g}" + (f"\u00a0{pu[k]}" if pu.get(k) and pu[k] != "1" else "")
            for k, v in r["parameters"].items()
        ]
        if "options" in r:
            ps += [f"{k}={'|'.join(v)}" for k, v in r["options"].items()]
        text = "parameters: " + ", ".join(ps) if ps else "parameters: none"
        text = textwrap.fill(text, width, initial_indent=indent, subsequent_indent=indent + "  ")
        print(text.replace("\u00a0", " "))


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
