"""What the command line accepts, known without importing JAX.

The CLI checks its arguments before the (seconds-long) import of JAX, so a typo costs a fraction
of a second: these tables mirror the model registry (`jaxphase._models.registry.MODELS`), the
noisy models (`jaxphase._stochastic.noise.NOISY_MODELS`) and the figures
(`jaxphase._gallery.FIGURES`). ``tests/test_cli_args.py`` checks that they agree with the live
objects: every name, default and parameter requirement.

Nothing here imports numpy or JAX.
"""

from __future__ import annotations

import difflib
import math

# A requirement on a parameter value: (test, the text the model's own check prints).
_ANY = (lambda v: True, "finite")
_POS = (lambda v: v > 0, "> 0")
_NONNEG = (lambda v: v >= 0, ">= 0")
_NONPOS = (lambda v: v <= 0, "<= 0")


def _req(kind, text=None):
    test, default_text = kind
    return (test, text or default_text)


#: Stuart-Landau's own cross check (``omega - c > 0``).
_OMEGA_MINUS_C = (
    ("omega", "c"),
    lambda omega, c: omega - c > 0,
    "omega - c must be > 0 (counter-clockwise rotation on the unit circle)",
)

#: ``--model NAME`` -> {"states": state names, "params": {name: (default, requirement)},
#: "options": {name: (default, allowed values)}, "cross": [(names, test, text)]}. The requirement texts are the models' own
#: (``check_param`` in each model's ``__check_init__``), so the message is the same either way.
MODELS: dict[str, dict] = {
    "van-der-pol": {
        "states": ("x", "v"),
        "params": {"mu": (1.0, _req(_POS, "> 0 for a Van der Pol limit cycle"))},
    },
    "stuart-landau": {
        "states": ("Re z", "Im z"),
        "params": {"omega": (1.0, _ANY), "c": (0.0, _ANY)},
        "cross": [_OMEGA_MINUS_C],
    },
    "fitzhugh-nagumo": {
        "states": ("v", "w"),
        "params": {"a": (0.7, _ANY), "b": (0.8, _NONNEG), "eps": (0.08, _POS), "I": (0.5, _ANY)},
    },
    "hodgkin-huxley": {
        "states": ("V", "m", "h", "n"),
        "params": {
            "I": (10.0, _ANY),
            "C": (1.0, _POS),
            "gNa": (120.0, _NONNEG),
            "gK": (36.0, _NONNEG),
            "gL": (0.3, _NONNEG),
            "ENa": (50.0, _ANY),
            "EK": (-77.0, _ANY),
            "EL": (-54.387, _ANY),
        },
    },
}


def _morris_lecar(I, gCa, V3, V4, phi, hint):  # noqa: E741
    return {
        "states": ("V", "w"),
        "params": {
            "I": (I, _ANY),
            "C": (20.0, _POS),
            "gL": (2.0, _NONNEG),
            "gCa": (gCa, _NONNEG),
            "gK": (8.0, _NONNEG),
            "VL": (-60.0, _ANY),
            "VCa": (120.0, _ANY),
            "VK": (-84.0, _ANY),
            "V1": (-1.2, _ANY),
            "V2": (18.0, _POS),
            "V3": (V3, _ANY),
            "V4": (V4, _POS),
            "phi": (phi, _POS),
            "hint": (hint, _ANY),
        },
    }


MODELS["morris-lecar"] = _morris_lecar(100.0, 4.4, 2.0, 30.0, 0.04, 85.0)
MODELS["morris-lecar-type-i"] = _morris_lecar(45.0, 4.0, 12.0, 17.4, 1 / 15, 100.0)
MODELS["belt-friction"] = {
    "states": ("x", "xd"),
    "params": {
        "m": (1.0, _POS),
        "k": (1000.0, _POS),
        "v": (0.1, _req(_POS, "> 0 (mirror x to model a belt moving in -x)")),
        "mu": (100.0, _POS),
        "alpha": (-0.3, _ANY),
        "beta": (-25.0, _req(_NONPOS, "<= 0 (Coulomb friction opposes slip)")),
        "gamma": (-0.3, _req(_NONPOS, "<= 0 (Stribeck friction opposes slip)")),
        "eps": (1e-3, _req(_POS, "> 0 (the smoothing width)")),
    },
    "options": {"mode": ("event", ("event", "smooth"))},
    "cross": [
        (
            ("mu", "beta", "gamma"),
            lambda mu, beta, gamma: mu > -(beta + gamma),
            "mu must exceed the kinetic friction at zero slip -(beta + gamma) (otherwise the "
            "stick set is not attracting)",
        )
    ],
}
MODELS["soft-impact"] = {
    "states": ("x", "v"),
    "params": {
        "forcing_frequency": (0.8, _POS),
        "zeta": (0.01, _req(_POS, "> 0 (a damping ratio; 0 has no stable response)")),
        "beta": (28.0, _req(_NONNEG, ">= 0 (a stiffness ratio)")),
        "gap": (1.0, _ANY),
        "amplitude": (1.0, _NONNEG),
    },
}

#: Models the CLI refuses for some commands (forced / hybrid); see each command.
FORCED = ("soft-impact",)
HYBRID = ("belt-friction",)

#: ``jaxphase return-times --model NAME``: the noisy models and their parameters.
NOISY_MODELS: dict[str, dict] = {
    "noisy-van-der-pol": {
        "params": {
            "mu": (1.0, _req(_POS, "> 0 for a Van der Pol limit cycle")),
            "n": (0.3, _req(_NONNEG, ">= 0 (a noise intensity)")),
            "alpha": (0.0, _ANY),
            "sigma": (0.6, _NONNEG),
            "theta": (0.1, _req(_POS, "> 0 (a mean-reversion rate)")),
        },
        "options": {
            "convention": (
                "amplitude",
                ("amplitude", "increment-variance", "stationary-variance"),
            )
        },
    },
    "noisy-stuart-landau": {
        "params": {
            "omega": (1.0, _ANY),
            "c": (0.0, _ANY),
            "D": (0.05, _req(_NONNEG, ">= 0 (a noise intensity)")),
        },
        "cross": [_OMEGA_MINUS_C],
    },
}

#: ``jaxphase figures --only``: the figure names, in the gallery's order.
FIGURES = (
    "fig3",
    "fig4",
    "fig5",
    "fig6a",
    "fig6b",
    "fig7a",
    "fig7b",
    "fig9",
    "fig10",
    "fig11a",
    "fig11b",
    "diffusion",
)

#: ``--solver`` choices: ``auto`` is find_limit_cycle's default (Dopri8, stiff fallback).
SOLVERS = ("auto", "dopri8", "tsit5", "kvaerno5")
#: ``jaxphase prc --method`` choices.
PRC_METHODS = ("adjoint", "autodiff", "direct")


class SpecError(ValueError):
    """An argument refused by the tables above (the CLI turns it into its one-line error)."""


def closest(name: str, choices) -> str:
    """`` (did you mean 'x'?)`` for the closest of ``choices`` (case-insensitive), or ``""``."""
    choices = list(choices)
    lower = {c.lower(): c for c in choices}
    if name.lower() in lower and lower[name.lower()] != name:
        return f" (did you mean {lower[name.lower()]!r}?)"
    hit = difflib.get_close_matches(name.lower(), list(lower), n=1, cutoff=0.6)
    return f" (did you mean {lower[hit[0]]!r}?)" if hit else ""


def format_defaults(spec: dict) -> str:
    """``mu (default 1), n (default 0.3), convention (default 'amplitude')``."""
    out = [f"{k} (default {d:g})" for k, (d, _) in spec.get("params", {}).items()]
    out += [f"{k} (default {d!r})" for k, (d, _) in spec.get("options", {}).items()]
    return ", ".join(out)


def parse_value(text: str) -> float | None:
    """A ``--param`` value as a float, or ``None`` if it is not a number."""
    try:
        return float(text)
    except ValueError:
        return None


def check_params(model: str, spec: dict, params: dict[str, str], kind: str = "model") -> None:
    """Refuse unknown parameter names, non-numbers, non-finite numbers and values the model's
    own ``__check_init__`` would refuse, naming the parameter and what it accepts."""
    numeric = spec.get("params", {})
    options = spec.get("options", {})
    for k, text in params.items():
        if k in options:
            allowed = options[k][1]
            if text not in allowed:
                raise SpecError(
                    f"--param {k} must be one of {', '.join(allowed)}, got {text!r}"
                    + closest(text, allowed)
                )
            continue
        if k not in numeric:
            raise SpecError(
                f"bad parameters for {kind} {model!r}: no parameter {k!r}"
                + closest(k, [*numeric, *options])
                + f"; its parameters are {format_defaults(spec)}"
            )
        v = parse_value(text)
        if v is None:
            raise SpecError(f"--param {k} must be a number, got {text!r}")
        if not math.isfinite(v):
            raise SpecError(f"--param {k} must be a finite number, got {text!r}")
        test, requirement = numeric[k][1]
        if not test(v):
            raise SpecError(f"--param {k}: {k} must be {requirement}, got {v:g}")
    cross = _cross_refusal(spec, params)
    if cross is not None:
        raise SpecError(cross)


def _cross_refusal(spec: dict, params: dict[str, str]) -> str | None:
    """The message of a requirement tying several parameters that ``params`` (with the
    defaults for the others) breaks, or ``None``."""
    numeric = spec.get("params", {})
    for names, test, text in spec.get("cross", ()):
        if not any(k in params for k in names):
            continue
        vals = [float(params[k]) if k in params else numeric[k][0] for k in names]
        if not test(*vals):
            got = ", ".join(f"{k}={v:g}" for k, v in zip(names, vals))
            return f"--param {', '.join(names)}: {text}, got {got}"
    return None


def refusal(spec: dict, params: dict[str, float]) -> str | None:
    """Why the model of ``spec`` would refuse ``params`` (numbers, the other parameters at
    their defaults), or ``None``: the same rules as `check_params` (tests compare it with the
    models' own checks)."""
    try:
        check_params("model", spec, {k: repr(float(v)) for k, v in params.items()})
    except SpecError as e:
        return str(e)
    return None
