"""``jaxphase return-times``: mean return times of a noisy oscillator to the paper's sections."""

from __future__ import annotations


def add_parser(sub):
    from ._args import int_in, positive_float, seed_int
    from ._spec import NOISY_MODELS

    p = sub.add_parser(
        "return-times",
        help="return-time statistics of a noisy oscillator to the three sections of the paper",
        description="Simulate --paths independent noisy paths of --cycles periods each (after a "
        "3-period transient) and print, for each of the paper's three sections (Sigma1: x = 0, "
        "Sigma2: x' = 0, Sigma3: x + x' = 0.1 with x' > 0), the mean, standard deviation and "
        "standard error of the return times in model time units, the number of returns and a "
        "status. Reproducible from --seed. Models and parameters: `jaxphase models`. An .ode "
        "file with wiener lines (an Ito SDE): its returns to the section through its "
        "deterministic cycle's phase-zero point, normal to the flow there (docs/cli.md).",
    )
    p.add_argument(
        "--model",
        default="noisy-van-der-pol",
        help=f"noisy model ({', '.join(sorted(NOISY_MODELS))}; default noisy-van-der-pol), or "
        "an XPPAUT .ode file with wiener noise: its returns to the section through its "
        "deterministic cycle's phase-zero point, normal to the flow",
    )
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="K=V",
        help="model parameter, e.g. --param n=0.3 --param convention=increment-variance",
    )
    p.add_argument(
        "--cycles",
        type=positive_float,
        default=1200.0,
        help="run length per path, in periods of the oscillator (the noise-free limit cycle's "
        "period, computed first; default 1200). Noise changes the mean period, so the number "
        "of returns is about cycles * period / mean",
    )
    p.add_argument(
        "--paths",
        type=int_in(1, 10**7),
        default=16,
        help="independent paths, in [1, 10**7] (default 16)",
    )
    p.add_argument(
        "--seed",
        type=seed_int,
        default=0,
        help="random seed, an integer in [-2**63, 2**63) (default 0)",
    )
    p.add_argument(
        "--dt",
        type=positive_float,
        default=0.005,
        help="fixed time step, model time units, > 0 (default 0.005)",
    )
    p.add_argument(
        "--scheme",
        choices=["sra1", "euler"],
        default="sra1",
        help="integration scheme (default sra1)",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run, check=check)
    return p


def check(args):
    """The model and its parameters, before JAX is imported (an .ode file: that it can be
    read and its --param values are numbers; whether it has noise is known once it is read)."""
    from . import CLIError
    from ._common import check_model_args, is_ode_file, split_params
    from ._spec import NOISY_MODELS, check_params, closest

    if args.model not in NOISY_MODELS and is_ode_file(args.model):
        check_model_args(args)
        return
    if args.model not in NOISY_MODELS:
        raise CLIError(
            f"--model: unknown noisy model {args.model!r}; known: "
            f"{', '.join(sorted(NOISY_MODELS))} (`jaxphase models` lists them)"
            + closest(args.model, NOISY_MODELS)
        )
    check_params(args.model, NOISY_MODELS[args.model], split_params(args.param), "noisy model")


def run(args):
    import inspect

    import jaxphase as jp

    from .._stochastic.noise import NOISY_MODELS
    from . import CLIError, _progress
    from ._common import is_ode_file, parse_params

    if args.model not in NOISY_MODELS and is_ode_file(args.model):
        return _run_file(args)
    factory = NOISY_MODELS[args.model]
    params = parse_params(args.param, _numeric_params(factory))
    valid = inspect.signature(factory).parameters
    unknown = [k for k in params if k not in valid]
    if unknown:
        defaults = ", ".join(
            f"{k} (default {p.default:g})"
            if isinstance(p.default, (int, float))
            else f"{k} (default {p.default!r})"
            for k, p in valid.items()
            if p.default is not inspect.Parameter.empty
        )
        raise CLIError(
            f"bad parameters for {args.model!r}: no parameter {', '.join(map(repr, unknown))}; "
            f"its parameters are {defaults}"
        )
    try:
        model = factory(**params)
    except TypeError as e:
        raise CLIError(f"bad parameters for {args.model!r}: {e}") from None
    # --cycles counts periods of the oscillator itself (period_hint is only a rough guess:
    # 2 pi for Van der Pol, whose period is 6.66 at mu = 1).
    _progress.say(f"finding the noise-free limit cycle of {args.model} ({_progress.COMPILES})")
    period = float(jp.find_limit_cycle(model.oscillator).period)
    return _report(args, model, period, None, _numeric_parameters(model))


def _numeric_parameters(model) -> dict:
    return {k: float(v) for k, v in vars(model).items() if getattr(v, "ndim", None) == 0}


def _run_file(args):
    """``return-times --model FILE.ode``: a file with ``wiener`` lines (an Itô SDE,
    `ODEFileNoisyOscillator`), its returns to the section through its deterministic cycle's
    phase-zero point (`phase_zero_section`)."""
    import jaxphase as jp

    from .._stochastic.noise import AbstractNoisyOscillator
    from . import CLIError, _progress
    from ._common import model_from_args, model_text

    model = model_from_args(args)
    if not isinstance(model, AbstractNoisyOscillator):
        raise CLIError(
            f"{model_text(args)} has no wiener noise (kind {model.kind!r}): return-times "
            "simulates a noisy model, an .ode file with 'wiener' lines or one of "
            f"{', '.join(sorted(_noisy_names()))}"
        )
    _progress.say(
        f"finding the noise-free limit cycle of {model_text(args)} ({_progress.COMPILES})"
    )
    cycle = jp.find_limit_cycle(model.oscillator)
    section = phase_zero_section(cycle, model_text(args))
    params = {k: v for k, v in model.parameters().items() if isinstance(v, float)}
    return _report(args, model, float(cycle.period), (section,), params)


def _noisy_names():
    from ._spec import NOISY_MODELS

    return NOISY_MODELS


#: The hysteresis of the phase-zero section, as a fraction of how far the cycle goes to the
#: section's negative side: far enough that noise jitter at the section is not a return, and
#: that the return half of the cycle re-arms it.
_REARM_FRACTION = 0.5


def phase_zero_section(cycle, name: str):
    """The hyperplane through the cycle's phase-zero point ``y0`` normal to the flow there,
    crossed along the flow: one return per period of the deterministic cycle (its mean return
    time tends to the period as the noise goes to 0). The hysteresis (``rearm``) is
    `_REARM_FRACTION` of the cycle's extent on the section's negative side. A cycle that
    crosses the plane along the flow more than once per turn (with that hysteresis) is refused
    in one line: its returns would not be periods."""
    import numpy as np

    from .._stochastic.sections import LinearSection
    from . import CLIError

    y0 = np.asarray(cycle.y0, dtype=float)
    f = np.asarray(cycle.velocities, dtype=float)[0]  # the field at phase zero (at y0)
    normal = f / np.linalg.norm(f)
    g = (np.asarray(cycle.states, dtype=float) - y0) @ normal
    rearm = _REARM_FRACTION * float(-g.min())
    # One turn of the sampled cycle from its most negative point, with the hysteresis rule of
    # the sections (count an upward zero crossing, then re-arm below -rearm).
    walk = np.roll(g, -int(np.argmin(g)))
    walk = np.append(walk, walk[0])
    count, armed = 0, True
    for a, b in zip(walk[:-1], walk[1:]):
        if armed and a < 0 <= b:
            count, armed = count + 1, False
        elif b < -rearm:
            armed = True
    if not (np.isfinite(rearm) and rearm > 0 and count == 1):
        raise CLIError(
            f"{name}: the section through the cycle's phase-zero point, normal to the flow, "
            f"is crossed {count} times per turn of the deterministic cycle, so its returns are "
            "not periods; use jp.return_times with sections of your own (docs/noise.md)"
        )
    return LinearSection(
        normal,
        float(normal @ y0),
        direction=1,
        rearm=rearm,
        name="Sigma0: the cycle's phase zero",
    )


def _report(args, model, period, sections, parameters):
    """Simulate, then print the return-time statistics of each section (the paper's three
    for ``sections=None``)."""
    from .._stochastic.schemes import EulerMaruyamaScheme, SRA1Scheme
    from . import CLIError
    from ._common import dump_json

    scheme = SRA1Scheme() if args.scheme == "sra1" else EulerMaruyamaScheme()
    try:
        rt = _simulate(model, args, period, scheme, sections)
    except ValueError as e:
        if str(e).startswith("dt"):
            raise CLIError(f"--dt {args.dt:g}: {e}") from None
        raise
    summary = rt.summary()
    bad = [k for k, v in summary.items() if v["status"] in ("NO_RETURNS", "ALL_DIVERGED")]
    if bad:
        raise CLIError(
            f"no return-time statistics for {', '.join(bad)} "
            f"({summary[bad[0]]['status']}); try a longer run or a smaller dt"
        )
    out = {
        "model": type(model).__name__,
        "parameters": parameters,
        "seed": args.seed,
        "paths": args.paths,
        "cycles_per_path": args.cycles,
        "period": period,
        "run_time_per_path": args.cycles * period,
        "dt": args.dt,
        "scheme": args.scheme,
        "diverged_paths": rt.num_diverged,
        "sections": summary,
    }
    if args.json:
        print(dump_json(out))
    else:
        for name, s in summary.items():
            print(
                f"{name:32s} mean {s['mean']:.5f} +- {s['stderr']:.5f}  std {s['std']:.4f}  "
                f"returns {s['num_returns']}  {s['status']}"
            )
    return 0


#: Runs of more chunks than this get a calibration run (same compiled program) for their
#: time-left line.
_CALIBRATE_ABOVE_CHUNKS = 200


def _simulate(model, args, period, scheme, sections=None):
    """`return_times` as the command line asks for it. With progress shown, a long run is
    preceded by a short calibration run of the same compiled program (the run length is one of
    its inputs, so it compiles once): the first call compiles, the second measures the seconds
    per chunk of steps, and the main run then shows an estimate of its time left."""
    import time

    from .._stochastic.return_times import CHUNK_LEN, _steps, return_times
    from . import _progress
    from ._common import seed_key

    def call(t1):
        return return_times(
            model,
            sections,
            key=seed_key(args.seed),
            num_paths=args.paths,
            t1=t1,
            transient=3 * period,
            dt=args.dt,
            scheme=scheme,
            max_store=2,
            # Paths are independent: one slice per device (the CLI gives the process one
            # device per core), bit for bit the one-device result.
            devices="all",
        )

    t1 = args.cycles * period
    chunks, _ = _steps(t1 + 3 * period, args.dt)
    what = f"simulating {args.paths} paths x {args.cycles:g} periods ({chunks * CHUNK_LEN:.3g} steps each)"
    if not _progress.enabled() or chunks <= _CALIBRATE_ABOVE_CHUNKS:
        _progress.say(f"{what} ({_progress.COMPILES})")
        return call(t1)
    _progress.say(f"{what}: compiling, then a short calibration run ({_progress.COMPILES})")
    cal_t1 = 20 * CHUNK_LEN * args.dt  # (+ the transient): a few dozen chunks
    call(cal_t1)  # compiles
    cal_chunks, _ = _steps(cal_t1 + 3 * period, args.dt)
    t0 = time.perf_counter()
    call(cal_t1)
    per_chunk = (time.perf_counter() - t0) / cal_chunks
    with _progress.time_left(what, per_chunk * chunks):
        return call(t1)


def _numeric_params(factory) -> list[str]:
    """Parameters of a noisy model (class or factory) with a numeric default: ``--param`` must
    give them numbers."""
    import inspect

    return [
        name
        for name, p in inspect.signature(factory).parameters.items()
        if isinstance(p.default, (int, float)) and not isinstance(p.default, bool)
    ]
