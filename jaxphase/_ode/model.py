"""`ODEFileOscillator` and `load_ode`: an XPPAUT .ode file as a jaxphase oscillator."""

from __future__ import annotations

import math
import os

import numpy as np

from .._models.base import ODEOscillator
from .errors import ODEFileError
from .file_fields import _ODEFileFields
from .line import refuse as refuse_line
from .parser import STIFF_METHODS, assignments, method_name, number, parse_ode
from .translate import aux_fn, check, explicit_time, vector_field_fn

#: XPPAUT's default integration time (TOTAL), the period hint of a file without ``@ total``.
XPP_DEFAULT_TOTAL = 20.0

#: The largest file read: XPPAUT's own files are under 4 kB; a megabyte parses in a few seconds.
MAX_FILE_BYTES = 1_000_000


class ODEFileOscillator(_ODEFileFields, ODEOscillator):
    """An oscillator read from an XPPAUT .ode file by [`jaxphase.load_ode`][] (final).

    It is an [`jaxphase.ODEOscillator`][] whose ``params`` is a dict of scalar float arrays
    named as in the file (lower-cased: XPPAUT names ignore case), so a sweep or gradient over a
    parameter never recompiles; ``state_names`` are the file's variables in file order and
    ``default_y0`` its ``init`` values (0 where none is given, as XPPAUT).

    Attributes:
        source: the file it came from (``"<string>"`` for text).
        aux_names: the file's ``aux`` outputs, evaluated by ``aux(t, y)``.
        options: the ``@`` options read (``total``, ``dt``, ``trans``, ``meth``, ``t0``), as text.
        sets: the names of the file's ``set`` blocks.
        notes: what was ignored while reading (plot options, ``bdry`` lines...).
        explicit_time: whether the right-hand side uses ``t`` (directly, or through fixed
            quantities and user functions): a forced, non-autonomous model, whose periodic
            orbits are not autonomous limit cycles. Syntactic (``0*t`` counts), known from the
            file without tracing; tools that need an autonomous field use it to refuse with a
            message naming the file.

    Example:
        >>> model = jp.load_ode("lecar.ode", iapp=0.1)
        >>> model.params["iapp"], model.state_names
        (Array(0.1, dtype=float64), ('v', 'w'))
        >>> model.aux(0.0, model.default_y0)["ica"]
    """

    # A one-variable file loads (a flow on the line); its cycle verbs refuse it (line.py).
    _min_states = 1

    def _find_limit_cycle(self, **options):
        return refuse_line(self, "find_limit_cycle")

    def _asymptotic_phase(self, cycle, y0s, **options):
        return refuse_line(self, "asymptotic_phase")

    def _isochron_map(self, cycle, xs, ys, **options):
        return refuse_line(self, "isochron_map")

    def _phase_response(self, cycle, **options):
        return refuse_line(self, "phase_response")

    def __init__(
        self,
        fn,
        params,
        *,
        y0,
        period_hint,
        names,
        source,
        aux_names=(),
        aux_function=None,
        options=(),
        sets=(),
        notes=(),
        explicit_time=False,
    ):
        ODEOscillator.__init__(self, fn, params, y0=y0, period_hint=period_hint, names=names)
        self._init_file(source, aux_names, aux_function, options, sets, notes, explicit_time)

    @property
    def stiff(self) -> bool:
        """Whether the file asks XPPAUT for a stiff (implicit) method: gear, stiff, backeul,
        2rb or cvode. A hint: pass a stiff solver (``solver=diffrax.Kvaerno5()``) where it helps."""
        return self.xpp_method in STIFF_METHODS


def _number_option(options, key, default, file, spec) -> float:
    """An ``@`` option's value as a number (``default`` without one)."""
    if key not in options:
        return default
    try:
        return float(options[key])
    except ValueError:
        raise ODEFileError(
            file, spec.option_lines.get(key), f"@ {key} must be a number, got {options[key]!r}"
        ) from None


def _file_fields(spec, options, aux_names=None, aux_function=None) -> dict:
    """The keyword arguments that every model class of a file takes: its auxiliaries (the
    file's own ``aux`` lines unless ``aux_names`` is given; a DAE passes its algebraic ones)
    and what the file set (``@`` options sorted by name, ``set`` blocks, load notes)."""
    if aux_names is None:
        aux_names, aux_function = tuple(spec.aux), aux_fn(spec) if spec.aux else None
    return dict(
        aux_names=aux_names,
        aux_function=aux_function,
        options=tuple(sorted(options.items())),
        sets=tuple(spec.sets),
        notes=tuple(spec.notes),
    )


def _read(source) -> tuple[str, str]:
    """(text, name for errors): a path to a file, or the text of one.

    A string is a path unless it has a line break: a model needs at least two lines (two
    equations), and a folder name may contain ``=`` or ``'`` (``runs/dir=1/vdp.ode``)."""
    if isinstance(source, os.PathLike) or (isinstance(source, str) and "\n" not in source):
        path = os.fspath(source)
        if not os.path.isfile(path):
            hint = " (the text of a file must have a line per statement)" if "=" in path else ""
            raise ValueError(f"no such .ode file: {path!r}{hint}")
        size = os.path.getsize(path)
        if size > MAX_FILE_BYTES:
            raise ODEFileError(
                path,
                None,
                f"the file has {size} bytes; .ode files are read up to {MAX_FILE_BYTES} bytes",
            )
        with open(path, encoding="utf-8", errors="replace") as f:
            return f.read(), path
    if not isinstance(source, str):
        raise ValueError(f"load_ode expects a path or the text of an .ode file, got {source!r}")
    if len(source) > MAX_FILE_BYTES:
        raise ODEFileError(
            "<string>",
            None,
            f"the text has {len(source)} characters; .ode files are read up to {MAX_FILE_BYTES}",
        )
    return source, "<string>"


def load_ode(source, *, set=None, y0=None, period_hint=None, **overrides):  # noqa: A002
    """Load an XPPAUT .ode file (a path, or the file's text) as a jaxphase oscillator.

    Reads the ODE subset of XPPAUT's format: ``x' = ...`` and ``dx/dt = ...``; ``par``/``param``/
    ``p`` (several per line, comma or space separated); ``init`` and ``x(0)=``; ``number``;
    fixed quantities ``name = expr``; user functions ``f(x, y) = ...``; ``aux`` outputs;
    ``!name = expr`` derived parameters; ``#`` comments and ``"`` notes; ``@`` options
    (``total`` sets the period hint); ``set name {...}``; ``done``. Built-ins: ``exp ln log
    log10 sqrt sin cos tan asin acos atan atan2 sinh cosh tanh abs sign heav min max mod flr
    not erf erfc``, ``if(c)then(a)else(b)``, ``^``/``**``, ``pi``, ``t``. Operator precedence
    is XPPAUT's, which is not C's: see docs/coming-from-xppaut.md. Names ignore case.

    Arrays (``x[1..n]' = ...`` with ``[j]`` index arithmetic, ``sum(i1,i2)of(...)``,
    ``shift``) are expanded as XPPAUT expands them (state names ``x1 ... xn``) and evaluated
    as vectors; tables (``table name % n xlo xhi formula``, ``table name file``) are
    interpolated as XPPAUT does; ``special`` network operators (``conv``, ``fconv``,
    ``sparse``, ``fsparse``, ``mmult``, ``fmmult``, ``findext``) are gathers and contractions
    (docs/coming-from-xppaut.md).

    Refused, with ``file:line: construct`` in a one-line `ODEFileError` (a ``ValueError``):
    state-dependent delays, ``markov``, the ``special`` operators other than
    conv/fconv/sparse/fsparse/mmult/fmmult/findext, Volterra integrals with delays, random functions
    (``ran``), a ``wiener`` that enters nonlinearly, ``#include``, DAEs beyond semi-explicit
    index 1. Unknown names and syntax errors name the file, line and token the same way. Values
    of ``par``/``init``/``number``/``set`` must be number literals (XPPAUT
    reads them with ``atof``: ``par a=2*pi`` is 2 there), and a constant part of an
    expression that is not finite (``1/0``) is refused; with parameters or states involved,
    arithmetic is IEEE at run time. The file is untrusted input: parsing and evaluation never
    recurse, files over `MAX_FILE_BYTES` and right-hand sides that expand to more than
    ``translate.MAX_OPERATIONS`` operations are refused (docs/coming-from-xppaut.md).

    Arguments:
        source: a path to an .ode file (a string without a line break, or a ``PathLike``;
            folder names may contain ``=``), or the file's text.
        set: the name of one of the file's ``set`` blocks to apply (parameters and initial
            values in it; its plot options are ignored).
        y0: initial state overriding the file's ``init`` (default: the file's, 0 elsewhere).
        period_hint: a rough period (default the file's ``@ total``, else XPPAUT's default
            total of 20): it only sets transient and search-window lengths.
        **overrides: parameter values (or a state's initial value) by name, applied last.

    DAEs (``0 = g`` constraints with ``solv z=guess``, semi-explicit index 1) are models of the
    differential variables whose field solves the constraints by Newton's method (NaN where
    that fails; the ``solv`` variables are aux outputs; dae.py). One state variable loads as a
    flow on the line, whose cycle verbs raise (it has no periodic orbit), or with ``@ fold=x``
    as a phase model on a circle of length ``@ tor_per`` (a reset model, line.py).

    A file with one ``global sign {condition} {x=...; y=...}`` event (sign +1 or -1, resets
    of state variables) is a reset model: an `ODEFileResetOscillator` (a
    `ResetODEOscillator`, docs/resets.md), which may have a single state variable.

    A file that XPPAUT iterates (``@ meth=discrete``, or an ``x(t+1)=`` line) is a map: an
    `ODEFileMap` (kind ``"map"``, `AbstractMap`). A file with ``wiener w1, ...`` lines is the
    Itô SDE ``dx = f dt + G dW`` (``f`` the right-hand side with the wieners at 0, ``G`` its
    exact derivative in them): an `ODEFileNoisyOscillator` (`AbstractNoisyOscillator`) whose
    ``oscillator`` is the deterministic part (docs/noise.md). A file with ``delay(x, tau)``
    (``tau`` of parameters; ``@ delay=`` the maximal delay; histories ``x(0) = f(t)``) is a
    delay model: an `ODEFileDelayOscillator` (docs/delays.md). A file with Volterra integrals
    (``int{K#u}``, ``int[q]{...}``, ``int{expr}``; integral equations ``u(t) = ...`` or ``volt
    u = ...``) is a Volterra model: an `ODEFileVolterraOscillator` (docs/volterra.md).

    Returns:
        An `ODEFileOscillator` (an `ODEOscillator`), an `ODEFileResetOscillator` for a file
        with a ``global`` event, an `ODEFileMap` for a map, an `ODEFileNoisyOscillator` for a
        file with ``wiener`` noise, an `ODEFileDelayOscillator` for a file with delays, an
        `ODEFileVolterraOscillator` for a file with ``int{...}``.

    Example:
        >>> model = jp.load_ode("lecar.ode", set="hopf", iapp=0.1)
        >>> cycle = jp.find_limit_cycle(model)
    """
    text, file = _read(source)
    y0_given = y0 is not None
    spec = parse_ode(text, file)
    check(spec)
    params = dict(spec.params)
    init = {k: v for k, (v, _) in spec.init.items()}
    options = dict(spec.options)
    states = [n for n, _, _ in spec.states]
    if set is not None:
        key = str(set).lower()
        if key not in spec.sets:
            known = ", ".join(sorted(spec.sets)) or "none"
            raise ValueError(f"{file}: no set {set!r} (sets: {known})")
        body, line = spec.sets[key]

        def where(msg, construct=None):
            return ODEFileError(file, line, msg, construct)

        ignored = []
        for k, text in assignments(body, where):
            if k in params:
                params[k] = number(k, text, where)
            elif k in states:
                init[k] = number(k, text, where)
            elif k == "total":
                options["total"] = repr(number(k, text, where))
            elif k.startswith("meth"):
                options["meth"] = method_name(k, text, where)
            else:
                ignored.append(k)
        if ignored:
            spec.notes.append(f"set {key}: ignored {', '.join(ignored)}")
    for k, v in overrides.items():
        name = k.lower()
        try:
            v = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a number, got {v!r}") from None
        if name in params:
            params[name] = v
        elif name in states:
            init[name] = v
        elif name in spec.numbers:
            raise ValueError(
                f"{name!r} is a 'number' (a constant) in {file}; only parameters can be set: "
                f"{sorted(params)}"
            )
        else:
            raise ValueError(
                f"{file} has no parameter {k!r}; parameters: {sorted(params) or 'none'}"
            )
    bad = [k for k, v in params.items() if not np.isfinite(v)]
    if bad:
        raise ValueError(f"parameter {bad[0]} must be finite, got {params[bad[0]]}")
    if y0 is None:
        y0 = [init.get(n, 0.0) for n in states]
    if period_hint is None:
        try:
            period_hint = float(options.get("total", XPP_DEFAULT_TOTAL))
        except ValueError:
            raise ODEFileError(
                file,
                spec.option_lines.get("total"),
                f"@ total must be a number, got {options['total']!r}",
            ) from None
        if not (period_hint > 0 and math.isfinite(period_hint)):
            period_hint = XPP_DEFAULT_TOTAL
    if spec.map_lines or options.get("meth") == "discrete":  # XPPAUT iterates it: a map
        from .map_model import map_model

        return map_model(spec, params, y0=y0, options=options, file=file)
    # One variable loads: a flow on the line, whose cycle verbs refuse it; on a circle
    # (@ fold=x) a phase model, made a reset model below (line.py); with a global reset it
    # oscillates.
    method = options.get("meth")
    if method in STIFF_METHODS:
        spec.notes.append(
            f"meth={method} is a stiff method in XPPAUT: find_limit_cycle's default solver "
            "(solver=None) falls back to the stiff Kvaerno5 when Dopri8 fails; pass "
            "a stiff solver (solver=diffrax.Kvaerno5()) to use one from the start"
        )
    if spec.kernels:  # int{...}: a Volterra model (volterra.py, docs/volterra.md)
        from .volterra_model import volterra_model

        return volterra_model(
            spec,
            params,
            y0,
            period_hint,
            options,
            **_file_fields(spec, options),
            explicit_time=explicit_time(spec),
        )
    if spec.delays:  # delay(x, tau): a delay model (delays.py, docs/delays.md)
        other = [
            (what, line)
            for what, line in (
                ("wiener noise", spec.wieners[0][1] if spec.wieners else None),
                ("a DAE (0 = ..., solv)", spec.constraints[0][1] if spec.constraints else None),
            )
            if line is not None
        ]
        if other:
            what, line = other[0]
            raise ODEFileError(
                file, line, f"delays together with {what} are not supported", "delay"
            )
        from .delay_model import delay_model

        return delay_model(
            spec,
            params,
            y0,
            y0_given,
            period_hint,
            options,
            **_file_fields(spec, options),
            explicit_time=explicit_time(spec),
        )
    field, time = vector_field_fn(spec), explicit_time(spec)
    aux_names, aux_function = tuple(spec.aux), aux_fn(spec) if spec.aux else None
    if spec.algebraic or spec.constraints:  # a DAE: the algebraic variables solved in the field
        from . import dae

        dae.check(spec)
        field, time = dae.vector_field_fn(spec), time or dae.uses_time(spec)
        aux_names, aux_function = dae.aux_names(spec), dae.aux_function(spec)
    if spec.folds and not (len(states) == 1 and not spec.globals and states[0] in spec.folds):
        spec.notes.append(
            "ignored @ fold=" + ",".join(sorted(spec.folds)) + " (read for a one-variable file: "
            "a phase model on a circle)"
        )
    if len(states) == 1 and not spec.globals and states[0] in spec.folds:
        from .line import circle_model
        from .reset_model import ODEFileResetOscillator

        if time:
            raise ODEFileError(
                file,
                spec.states[0][2],
                f"a phase model on a circle (@ fold={states[0]}) whose right-hand side reads t "
                "is not autonomous: not supported",
                "fold",
            )
        return circle_model(
            spec,
            field,
            params,
            y0=y0,
            period=_number_option(options, "tor_per", 2 * math.pi, file, spec),
            make=ODEFileResetOscillator,
            period_hint=period_hint,
            names=states,
            source=file,
            **_file_fields(spec, options, aux_names, aux_function),
        )
    if spec.wieners:  # an SDE: noise_model.py
        if spec.algebraic or spec.constraints:
            raise ODEFileError(
                file,
                spec.wieners[0][1],
                "wiener noise in a DAE (0 = ..., solv) is not supported",
                "wiener",
            )
        from .noise_model import noisy_model

        return noisy_model(
            spec,
            ODEFileOscillator,
            params,
            y0=y0,
            period_hint=period_hint,
            options=options,
            file=file,
        )
    if spec.globals:
        from .events import check_globals, directions, event_fn, reset_fn
        from .reset_model import ODEFileResetOscillator

        check_globals(spec)
        return ODEFileResetOscillator(
            field,
            event_fn(spec),
            reset_fn(spec),
            params,
            y0=y0,
            direction=directions(spec),
            period_hint=period_hint,
            names=states,
            source=file,
            **_file_fields(spec, options, aux_names, aux_function),
        )
    return ODEFileOscillator(
        field,
        params,
        y0=y0,
        period_hint=period_hint,
        names=states,
        source=file,
        **_file_fields(spec, options, aux_names, aux_function),
        explicit_time=time,
    )
