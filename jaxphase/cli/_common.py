"""Argument helpers shared by subcommands.

Parsing and the ``check_*`` functions import neither numpy nor JAX (they run before JAX is
imported, see `jaxphase.cli._gate`); the rest import what they need when called.
"""

from __future__ import annotations

import json
import os

from . import _spec
from ._args import positive_float


def add_model_args(parser, default: str | None = "van-der-pol") -> None:
    parser.add_argument(
        "--model",
        default=default,
        required=default is None,
        help=f"model name ({', '.join(sorted(_spec.MODELS))}) or an XPPAUT .ode file; "
        f"default {default}",
    )
    parser.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="K=V",
        help="model parameter, e.g. --param mu=2.0 (repeatable; `jaxphase models` lists them)",
    )


#: ``--solver`` choices: ``auto`` is find_limit_cycle's default (Dopri8, stiff fallback).
SOLVERS = _spec.SOLVERS


def add_cycle_args(parser) -> None:
    """``--period-guess`` and ``--solver``: how the limit cycle is searched for."""
    parser.add_argument(
        "--period-guess",
        type=positive_float,
        default=None,
        metavar="T",
        help="a rough period of the cycle (model time units, > 0; default: the model's hint). "
        "The scan for the period grows its window when the guess is too short",
    )
    parser.add_argument(
        "--solver",
        choices=SOLVERS,
        default="auto",
        help="integrator for the cycle: auto (Dopri8, falling back to stiff Kvaerno5 when it hits "
        "its step limit; default), dopri8, tsit5 or kvaerno5 (stiff, e.g. Van der Pol mu > 100)",
    )


def split_params(pairs: list[str]) -> dict[str, str]:
    """``K=V`` pairs to ``{K: V}`` (strings), or a one-line error naming the bad pair."""
    from . import CLIError

    out = {}
    for p in pairs:
        k, eq, v = p.partition("=")
        k, v = k.strip(), v.strip()
        if not eq or not k:
            raise CLIError(f"--param expects K=V (e.g. --param mu=2), got {p!r}")
        out[k] = v
    return out


def check_model_args(args, command: str | None = None) -> None:
    """``--model`` and ``--param``, checked without JAX: a built-in name (with a suggestion
    for a misspelt one) and its parameters against `jaxphase.cli._spec.MODELS`, or a readable
    .ode file whose ``--param`` values are numbers (its names are checked when it is read)."""
    from . import CLIError

    params = split_params(args.param)
    if is_ode_file(args.model):
        if not os.path.isfile(args.model):
            what = (
                "is a folder, not an .ode file"
                if os.path.isdir(args.model)
                else "no such .ode file"
            )
            raise CLIError(f"--model {args.model!r}: {what}")
        if not os.access(args.model, os.R_OK):
            raise CLIError(f"--model {args.model!r}: the .ode file cannot be read (permissions)")
        for k, v in params.items():
            if k.lower() == "set":
                continue
            x = _spec.parse_value(v)
            if x is None:
                raise CLIError(f"--param {k} must be a number, got {v!r}")
            if x != x or x in (float("inf"), float("-inf")):
                raise CLIError(f"--param {k} must be a finite number, got {v!r}")
        return
    if args.model not in _spec.MODELS:
        raise CLIError(
            f"--model: unknown model {args.model!r}; known models: "
            f"{', '.join(sorted(_spec.MODELS))}, or a path to an XPPAUT .ode file"
            + _spec.closest(args.model, _spec.MODELS)
        )
    _spec.check_params(args.model, _spec.MODELS[args.model], params)


def model_states(args) -> int | None:
    """The number of states of a built-in ``--model`` (``None`` for an .ode file)."""
    spec = _spec.MODELS.get(args.model)
    return None if spec is None or is_ode_file(args.model) else len(spec["states"])


def model_text(args) -> str:
    """``van-der-pol (mu=2)`` / ``ml1.ode``: the model as the command line named it."""
    name = os.path.basename(args.model) if is_ode_file(args.model) else args.model
    return name + (f" ({', '.join(args.param)})" if args.param else "")


def cycle_settings(args) -> dict:
    """``period_guess`` and ``solver`` keywords for find_limit_cycle / cycle_sweep (the values
    were checked by their argparse types)."""
    guess = getattr(args, "period_guess", None)
    name = getattr(args, "solver", "auto")
    if name == "auto":
        solver = None
    else:
        import diffrax as dfx

        from .._cycle.flow import stiff_solver

        solver = {"dopri8": dfx.Dopri8, "tsit5": dfx.Tsit5, "kvaerno5": stiff_solver}[name]()
    return {"period_guess": guess, "solver": solver}


def find_cycle(model, args):
    """The model's limit cycle (a map's cycle of ``k`` iterates) with the command line's
    ``--period-guess`` / ``--solver``."""
    import jaxphase as jp

    from . import _progress

    what = "the cycle of the map" if model.kind == "map" else "the limit cycle of"
    _progress.say(f"finding {what} {model_text(args)} ({_progress.COMPILES})")
    return jp.find_limit_cycle(model, **cycle_settings(args))


def note(args, message: str) -> None:
    """One line on stderr, ``jaxphase COMMAND: note: message``, shown always (not only on a
    terminal): it says what a result is of."""
    import sys

    from . import _progress

    _progress.clear()
    print(f"jaxphase {args.command}: note: {message}", file=sys.stderr, flush=True)


def deterministic_part(model, args, what: str):
    """The model a deterministic command (cycle, prc, isochrons, sweep) works on: for a noisy
    model (an .ode file with ``wiener`` lines: an Itô SDE, not an oscillator) its deterministic
    part ``model.oscillator``, said in one `note` (``fhn_noise.ode has wiener noise: the cycle
    of its deterministic part (noise off)``); any other model itself. ``what`` names the
    command's result (``"the cycle"``)."""
    from .._stochastic.noise import AbstractNoisyOscillator

    # A noisy model is no AbstractOscillator (it has no ``kind``): its deterministic part is.
    if not isinstance(model, AbstractNoisyOscillator):
        return model
    note(args, f"{model_text(args)} has wiener noise: {what} of its deterministic part (noise off)")
    return model.oscillator


def refuse_map(model, args, what: str) -> None:
    """A one-line refusal (exit status 2) for a map (``model.kind == "map"``, a discrete-time
    system: `load_ode` of an ``x(t+1)=`` or ``@ meth=discrete`` file) in a command for flows;
    ``what`` says what the map lacks. Said before any computation."""
    from . import CLIError

    if model.kind == "map":
        raise CLIError(
            f"{model_text(args)} is a map (kind 'map', a discrete-time system): {what}; "
            f"'jaxphase cycle --model {args.model}' finds its cycle (its k points and multipliers)"
        )


def refuse_one_state(model, args, what: str) -> None:
    """A one-line refusal (exit status 2) for a command that needs two state variables, on a
    model with one. A flow on the line (kind ``"smooth"``) gets the verbs' own refusal (it has
    no periodic orbit; raised by `find_limit_cycle` before anything is traced); a phase model
    on a circle (``@ fold``, kind ``"reset"``) is told what works on it."""
    import jaxphase as jp

    from . import CLIError

    if model.n >= 2:
        return
    if model.kind == "smooth":
        jp.find_limit_cycle(model)  # the verb's one-line ValueError (a flow on the line)
    raise CLIError(
        f"{model_text(args)} has one state variable ({model.state_names[0]}): {what} needs "
        "two; 'jaxphase cycle' and 'jaxphase prc' work on it"
    )


def parse_params(pairs: list[str], numeric: list[str] | None = None) -> dict:
    """``K=V`` pairs to a dict; V is a float where it parses, else a string (e.g.
    ``mode=event``). Names in ``numeric`` must be finite numbers: a clear error names the bad
    one and its value."""
    import math

    from . import CLIError

    out = {}
    for k, v in split_params(pairs).items():
        try:
            out[k] = float(v)
        except ValueError:
            if numeric is not None and k in numeric:
                raise CLIError(f"--param {k} must be a number, got {v!r}") from None
            out[k] = v
        else:
            if numeric is not None and k in numeric and not math.isfinite(out[k]):
                raise CLIError(f"--param {k} must be a finite number, got {v!r}")
    return out


def numeric_fields(model) -> list[str]:
    """The names of a model's numeric (array) parameters, in field order."""
    import dataclasses

    return [
        f.name
        for f in dataclasses.fields(model)
        if getattr(getattr(model, f.name), "ndim", None) == 0
    ]


def is_ode_file(name: str) -> bool:
    """``--model`` names an XPPAUT .ode file (a path ending in .ode, or an existing file)."""
    return name.lower().endswith(".ode") or (name not in _spec.MODELS and os.path.isfile(name))


def model_from_args(args):
    """The model ``--model`` / ``--param`` name (checked before by `check_model_args`)."""
    from . import CLIError

    if is_ode_file(args.model):
        from .._ode import load_ode

        # Every --param is a number except set=NAME (a `set` block of the file).
        params = parse_params(args.param)
        for k, v in params.items():
            if isinstance(v, str) and k != "set":
                raise CLIError(f"--param {k} must be a number, got {v!r}")
        return load_ode(args.model, **params)
    from .._models.registry import MODELS, make_model

    if args.model not in MODELS:
        raise CLIError(f"unknown model {args.model!r}; run 'jaxphase models' for the list")
    numeric = numeric_fields(MODELS[args.model]())
    return make_model(args.model, **parse_params(args.param, numeric))


def check_range(flag: str, lim) -> None:
    """A ``LO HI`` pair of finite numbers with ``LO < HI``, or a one-line error naming ``flag``."""
    import math

    from . import CLIError

    if not (all(math.isfinite(v) for v in lim) and lim[0] < lim[1]):
        raise CLIError(f"{flag} must be LO HI with LO < HI, got {lim[0]:g} {lim[1]:g}")


def check_out_folder(out: str, files=()) -> None:
    """``--out`` must be a writable folder (created here if missing), and none of ``files`` in
    it may be a folder (``chunks``, which must be one, excepted): said before any computation,
    naming the flag and the path."""
    from .._files import check_writable_folder
    from . import CLIError

    if os.path.exists(out) and not os.path.isdir(out):
        raise CLIError(f"--out {out!r} exists and is not a folder")
    try:
        check_writable_folder(out)
    except OSError as e:
        raise CLIError(f"--out {out!r}: {e.strerror}") from None
    for name in files:
        p = os.path.join(out, name)
        if name == "chunks":
            if os.path.exists(p) and not os.path.isdir(p):
                raise CLIError(f"--out {out!r}: {p} exists and is not a folder")
        elif os.path.isdir(p):
            raise CLIError(f"--out {out!r}: {p} is a folder, where the file {name} goes")


def model_label(model) -> str:
    """``VanDerPol(mu=2)``: the class and its numeric parameters, for titles."""
    from .._models.labels import model_label

    return model_label(model)


def to_jsonable(x):
    import numpy as np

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
        if isinstance(v, float):
            # Strict JSON has no NaN/inf: null, as the status fields say why.
            return v if np.isfinite(v) else None
        return v
    if np.issubdtype(a.dtype, np.floating):
        return [to_jsonable(v) for v in a]
    return a.tolist()


def dump_json(obj) -> str:
    return json.dumps(to_jsonable(obj), indent=2)


def seed_key(seed: int):
    """``jax.random.key(seed)`` for a 64-bit integer seed, built without running a jax program
    (the threefry key of ``seed`` is its high and low 32-bit words; tests/cli check it equals
    ``jax.random.key``)."""
    import jax
    import numpy as np

    seed = int(seed)
    words = np.array([(seed >> 32) & 0xFFFFFFFF, seed & 0xFFFFFFFF], dtype=np.uint32)
    return jax.random.wrap_key_data(words, impl="threefry2x32")
