"""``jaxphase isochrons``: an isochron map written to disk as figures and data."""

import json
import os
import sys


def add_parser(sub):
    from ._args import finite_float, fraction, int_in
    from ._common import add_cycle_args, add_model_args

    p = sub.add_parser(
        "isochrons",
        help="asymptotic-phase map on a grid: PNG figures + .npz data",
        description="Compute the asymptotic phase of every point of an N x N grid of initial "
        "conditions and write isochrons.png (phase field and isochrons), phase_surface.png, "
        "phase_map.npz (grid, phase in rad in [0, 2 pi) with zero at the cycle's maximum of the "
        "first state, PhaseStatus codes: 0 CONVERGED, see docs/conventions.md) and summary.json "
        "(model and parameters, settings, status counts, wall seconds of the map including "
        "compilation) to --out. belt-friction (event mode) uses the exact event-driven map; "
        "for forced models (soft-impact) the phase is relative to the forcing. An .ode file "
        "with wiener noise: the map of its deterministic part (noise off); maps and "
        "one-variable files are refused (docs/cli.md).",
    )
    add_model_args(p)
    add_cycle_args(p)
    p.add_argument(
        "--grid",
        type=int_in(2, 20000),
        default=200,
        help="grid points per axis, in [2, 20000] (default 200)",
    )
    p.add_argument(
        "--xlim",
        type=finite_float,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="first-axis range (default: the cycle's extent plus half of it on each side)",
    )
    p.add_argument(
        "--ylim",
        type=finite_float,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="second-axis range (default as --xlim)",
    )
    p.add_argument(
        "--axes",
        type=int_in(0),
        nargs=2,
        default=(0, 1),
        metavar=("I", "J"),
        help="state components on the axes (models with > 2 states; default 0 1)",
    )
    p.add_argument(
        "--levels",
        type=int_in(1, 1000),
        default=10,
        help="number of isochron lines, in [1, 1000] (default 10)",
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument(
        "--chunk-size",
        type=int_in(1, 10**8),
        default=20000,
        help="points per compiled call; bounds memory (default 20000)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep per-chunk checkpoints in OUT/chunks and resume from them",
    )
    p.add_argument(
        "--phase-tol",
        type=fraction,
        default=1e-9,
        help="target phase error in rad, in (0, 1) (default 1e-9)",
    )
    p.add_argument(
        "--rtol",
        type=fraction,
        default=1e-9,
        help="solver relative and absolute tolerance (default 1e-9; the README benchmark uses "
        "--rtol 1e-7 --phase-tol 1e-6, error ~3e-9 rad)",
    )
    p.add_argument(
        "--single-device",
        action="store_true",
        help="do not shard the grid across devices (by default every device of this process is used;"
        " on CPU the CLI exposes each core as a device)",
    )
    g = p.add_argument_group(
        "several processes / hosts (jax.distributed)",
        "Run the same command on every host (or every rank of srun/mpirun); the grid's chunks are "
        "split between the processes and only process 0 writes the figures and data. With "
        "--resume put --out on a shared file system: every process then resumes from the chunks "
        "any process finished. See docs/scaling.md.",
    )
    g.add_argument(
        "--coordinator",
        metavar="HOST:PORT",
        default=None,
        help="address of process 0 (jax.distributed coordinator)",
    )
    g.add_argument(
        "--num-processes", type=int_in(1), default=None, metavar="P", help="number of processes"
    )
    g.add_argument(
        "--process-id", type=int_in(0), default=None, metavar="I", help="this process, 0..P-1"
    )
    g.add_argument(
        "--distributed",
        action="store_true",
        help="initialise jax.distributed from the cluster environment (SLURM, Open MPI) instead",
    )
    p.set_defaults(func=run, check=check)
    return p


def run(args):
    import json

    import jax
    import numpy as np

    import jaxphase as jp

    from .._distributed import process_split
    from .._files import write_text
    from . import CLIError, _preload, _progress
    from ._common import (
        deterministic_part,
        dump_json,
        model_from_args,
        model_label,
        refuse_map,
        refuse_one_state,
    )

    rank = _start_processes(args, jp)
    loaded = model_from_args(args)
    model = deterministic_part(loaded, args, "the isochrons")
    refuse_map(model, args, "it has no asymptotic phase, so no isochrons")
    refuse_one_state(model, args, "an isochron map (a grid of two states)")
    i, j = args.axes
    if not (0 <= i < model.n and 0 <= j < model.n and i != j):
        raise CLIError(f"--axes must be two distinct indices in [0, {model.n}), got {i} {j}")
    # The hybrid kind (the belt in event mode; check() refused the smoothed belt) maps from
    # its own HybridCycle with the exact landing phases.
    belt = model.kind == "hybrid"
    ck = os.path.join(args.out, "chunks") if args.resume else None
    # The reset kind's phase kernel runs on one device (its hook refuses devices=): the grid
    # is then not sharded.
    devices = None if args.single_device or model.kind == "reset" else "all"
    settings = {"rtol": args.rtol, "atol": args.rtol, "phase_tol": args.phase_tol}
    if not args.resume and jax.process_count() == 1:
        # The map's kernel needs only the cycle's shapes: traced and compiled in the background
        # while the cycle is found (a smooth model; a resume may need no kernel at all).
        from .._phase import prefetch_phase_kernel

        prefetch_phase_kernel(
            model, min(args.chunk_size, args.grid * args.grid), devices=devices, **settings
        )
    hybrid, cycle = _find_cycle(model, belt, ck, rank, args)
    st = np.asarray(cycle.states)

    def default(k):
        lo, hi = st[:, k].min(), st[:, k].max()
        pad = 0.5 * (hi - lo)
        return (float(lo - pad), float(hi + pad))

    xlim = tuple(args.xlim) if args.xlim else default(i)
    ylim = tuple(args.ylim) if args.ylim else default(j)
    common = dict(chunk_size=args.chunk_size, checkpoint_dir=ck, progress=_progress.enabled())
    _progress.say(
        f"computing the asymptotic phase on a {args.grid} x {args.grid} grid "
        f"({_progress.COMPILES}; the bar's rate includes the first chunk's compilation)"
    )
    if belt:
        # Exact phases from the landing on the belt: no convergence test. The verb runs the slip
        # arcs at min(rtol, phase_tol / 100), so phase_tol = 100 rtol runs them at --rtol.
        settings = {"rtol": args.rtol, "atol": args.rtol, "phase_tol": 100 * args.rtol}
        pm = jp.isochron_map(
            model, hybrid, xlim, ylim, args.grid, devices=devices, **common, **settings
        )
        pm.meta["processes"] = process_split(None)[1]
    else:
        pm = jp.isochron_map(
            model,
            cycle,
            xlim,
            ylim,
            args.grid,
            axes=(i, j),
            devices=devices,
            **common,
            **settings,
        )
    if rank != 0:  # process 0 writes the results
        print(json.dumps({"process": rank, "status": "done"}))
        return 0
    pm.save(os.path.join(args.out, "phase_map.npz"))
    label = model_label(model)
    plot = _preload.plot()
    plot.phase_map(
        pm,
        cycle,
        levels=args.levels,
        path=os.path.join(args.out, "isochrons.png"),
        # The default title: the model, its parameters and (for n > 2) the slice values.
    )
    plot.phase_surface(pm, path=os.path.join(args.out, "phase_surface.png"))
    summary = {
        "model": args.model,
        "label": label,
        "parameters": {k: v for k, v in model.parameters().items() if isinstance(v, float)},
        "grid": [args.grid, args.grid],
        "xlim": xlim,
        "ylim": ylim,
        "axes": [i, j],
        "settings": settings,
        "period": float(cycle.period),
        "status": pm.summary(),
        **_timing(pm, os.path.join(args.out, "summary.json")),
        "processes": pm.meta["processes"],
        "chunk_size": pm.meta["chunk_size"],
        "fingerprint": pm.meta["fingerprint"],
        "files": ["isochrons.png", "phase_surface.png", "phase_map.npz"],
    }
    notes = []
    if model is not loaded:
        summary["noise"] = (
            "off: the isochrons of the deterministic part of a model with wiener noise"
        )
    if model.kind == "forced":
        notes.append(
            "forced model: the phase is relative to the forcing (2 pi j / m for a period-m "
            "response); a period-1 response has phase 0 on its whole basin, and points attracted "
            "elsewhere are MAX_TIME"
        )
    if belt:
        notes.append("event model: exact phases from the first landing on the belt")
    if notes:
        summary["notes"] = notes
        for n in notes:
            print(f"jaxphase isochrons: note: {n}", file=sys.stderr)
    write_text(os.path.join(args.out, "summary.json"), dump_json(summary))
    print(
        json.dumps(
            {"out": args.out, "status": pm.summary(), "seconds": round(pm.meta["seconds"], 3)}
        )
    )
    converged = pm.summary().get("CONVERGED", 0)
    if converged == 0:
        raise RuntimeError(
            f"no point converged ({pm.summary()}); the files were written. Check --xlim/--ylim "
            "(the grid should surround the cycle) and docs/conventions.md for the status codes"
        )
    return 0


def check(args) -> None:
    """Everything knowable from the arguments alone, before any computation (and before JAX
    is imported)."""
    from . import CLIError
    from ._common import (
        check_model_args,
        check_out_folder,
        check_range,
        model_states,
        split_params,
    )
    from ._resources import check_fits, phase_map_bytes
    from ._spec import HYBRID

    check_model_args(args)
    if args.model in HYBRID and split_params(args.param).get("mode", "event") != "event":
        raise CLIError(_SMOOTH_BELT)
    for name in ("xlim", "ylim"):
        if getattr(args, name) is not None:
            check_range(f"--{name}", getattr(args, name))
    i, j = args.axes
    n = model_states(args)
    if i == j or (n is not None and not (i < n and j < n)):
        where = f"[0, {n})" if n is not None else "the model's states"
        raise CLIError(f"--axes must be two distinct indices in {where}, got {i} {j}")
    _check_processes(args)
    check_fits(
        f"--grid {args.grid} ({args.grid**2:,} points)",
        phase_map_bytes(args.grid),
        "Use a smaller --grid.",
    )
    check_out_folder(args.out, OUTPUTS)


_SMOOTH_BELT = (
    "belt-friction: the CLI map uses the exact event model (--param mode=event); the "
    "smoothed mode is stiff, see jp.isochron_map and docs/stick-slip.md"
)


def _check_processes(args) -> None:
    from . import CLIError

    explicit = [args.coordinator, args.num_processes, args.process_id]
    if args.distributed or all(v is None for v in explicit):
        return
    if any(v is None for v in explicit):
        raise CLIError(
            "--coordinator, --num-processes and --process-id go together (or use --distributed)"
        )
    if not 0 <= args.process_id < args.num_processes:
        raise CLIError(f"--process-id must be in [0, {args.num_processes}), got {args.process_id}")


OUTPUTS = ("phase_map.npz", "isochrons.png", "phase_surface.png", "summary.json", "chunks")


def _find_cycle(model, belt, ck, rank, args):
    """``(hybrid_or_None, LimitCycle)``; with --resume the cycle is cached in ``ck`` (keyed by
    the model's parameter values), so a resume does not spend the shooting again."""
    import jaxphase as jp

    from .._checkpoint import fingerprint, load_cached, save_cached
    from .._cycle.result import LimitCycle
    from .._nonsmooth.cycle import HybridCycle

    cls = HybridCycle if belt else LimitCycle
    path = os.path.join(ck, "cycle.npz") if ck else None
    from ._common import cycle_settings, find_cycle

    key = fingerprint(
        "cli-cycle",
        cls.__qualname__,
        type(model),
        model,
        repr(sorted(cycle_settings(args).items())),
    )
    cyc = load_cached(path, cls, key) if path else None
    if cyc is None:
        cyc = jp.find_limit_cycle(model, num_points=5000) if belt else find_cycle(model, args)
        if path and rank == 0 and type(cyc) is cls:  # (forced models: another type, not cached)
            save_cached(path, cyc, key)
    return (cyc, cyc.as_limit_cycle()) if belt else (None, cyc)


def _timing(pm, summary_path) -> dict:
    """``seconds_including_compilation`` of the whole map: this run's when it computed every
    chunk; after a resume the first run's figure (from the old summary.json of the same sweep)
    or else the sum of the chunks' recorded compute times, with this run's under ``resume``."""
    info = pm.meta.get("chunks", {})
    if not info.get("loaded"):
        return {"seconds_including_compilation": pm.meta["seconds"]}
    total, source = info.get("chunk_seconds"), "sum of the chunks' recorded compute times"
    try:
        with open(summary_path, encoding="utf-8") as f:
            old = json.load(f)
        if old.get("fingerprint") == pm.meta.get("fingerprint") and isinstance(
            old.get("seconds_including_compilation"), (int, float)
        ):
            total, source = old["seconds_including_compilation"], "the first run's summary"
    except (OSError, ValueError, AttributeError):
        pass
    return {
        "seconds_including_compilation": total,
        "resume": {
            "seconds": pm.meta["seconds"],
            "chunks_loaded": info.get("loaded"),
            "chunks_computed": info.get("computed"),
            "chunks_rejected": info.get("rejected"),
            "seconds_including_compilation_from": source,
        },
    }


def _start_processes(args, jp) -> int:
    """Initialise jax.distributed when asked (before any JAX work); return this process's rank
    (the arguments were checked by `check`)."""
    explicit = [args.coordinator, args.num_processes, args.process_id]
    if not args.distributed and all(v is None for v in explicit):
        return 0
    rank, _ = jp.distributed_initialize(args.coordinator, args.num_processes, args.process_id)
    return rank
