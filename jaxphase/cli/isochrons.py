"""``jaxphase isochrons``: an isochron map written to disk as figures and data."""

import os


def add_parser(sub):
    from ._common import add_model_args

    p = sub.add_parser(
        "isochrons",
        help="asymptotic-phase map on a grid: PNG figures + .npz data",
        description="Compute the asymptotic phase of every point of an N x N grid of initial "
        "conditions and write isochrons.png (phase field and isochrons), phase_surface.png, "
        "phase_map.npz (grid, phase in rad, status codes) and summary.json to --out.",
    )
    add_model_args(p)
    p.add_argument("--grid", type=int, default=200, help="grid points per axis (default 200)")
    p.add_argument(
        "--xlim",
        type=float,
        nargs=2,
        default=None,
        metavar=("LO", "HI"),
        help="first-axis range (default: the cycle's extent, enlarged)",
    )
    p.add_argument("--ylim", type=float, nargs=2, default=None, metavar=("LO", "HI"))
    p.add_argument(
        "--axes",
        type=int,
        nargs=2,
        default=(0, 1),
        metavar=("I", "J"),
        help="state components on the axes (models with > 2 states)",
    )
    p.add_argument("--levels", type=int, default=10, help="number of isochron lines (default 10)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--chunk-size", type=int, default=20000)
    p.add_argument(
        "--resume",
        action="store_true",
        help="keep per-chunk checkpoints in OUT/chunks and resume from them",
    )
    p.add_argument("--phase-tol", type=float, default=1e-9, help="target phase error in rad")
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "--single-device",
        action="store_true",
        help="do not shard the grid across devices (by default every JAX device is used;"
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
    g.add_argument("--num-processes", type=int, default=None, metavar="P")
    g.add_argument("--process-id", type=int, default=None, metavar="I", help="this process, 0..P-1")
    g.add_argument(
        "--distributed",
        action="store_true",
        help="initialise jax.distributed from the cluster environment (SLURM, Open MPI) instead",
    )
    p.set_defaults(func=run)


def run(args):
    import json

    import numpy as np

    import jaxphase as jp
    from jaxphase import plot

    from . import CLIError
    from ._common import dump_json, model_from_args

    if args.grid < 2 or args.grid > 20000:
        raise CLIError(f"--grid must be in [2, 20000], got {args.grid}")
    rank = _start_processes(args, jp, CLIError)
    model = model_from_args(args)
    cycle = jp.find_limit_cycle(model)
    st = np.asarray(cycle.states)
    i, j = args.axes
    if not (0 <= i < model.n and 0 <= j < model.n and i != j):
        raise CLIError(f"--axes must be two distinct indices in [0, {model.n}), got {i} {j}")

    def default(k):
        lo, hi = st[:, k].min(), st[:, k].max()
        pad = 0.5 * (hi - lo)
        return (float(lo - pad), float(hi + pad))

    xlim = tuple(args.xlim) if args.xlim else default(i)
    ylim = tuple(args.ylim) if args.ylim else default(j)
    os.makedirs(args.out, exist_ok=True)
    pm = jp.isochron_map(
        model,
        cycle,
        xlim,
        ylim,
        args.grid,
        axes=(i, j),
        chunk_size=args.chunk_size,
        checkpoint_dir=os.path.join(args.out, "chunks") if args.resume else None,
        progress=not args.no_progress,
        phase_tol=args.phase_tol,
        devices=None if args.single_device else "all",
    )
    if rank != 0:  # process 0 writes the results
        print(json.dumps({"process": rank, "status": "done"}))
        return 0
    pm.save(os.path.join(args.out, "phase_map.npz"))
    plot.phase_map(pm, cycle, levels=args.levels, path=os.path.join(args.out, "isochrons.png"))
    plot.phase_surface(pm, path=os.path.join(args.out, "phase_surface.png"))
    summary = {
        "model": args.model,
        "grid": [args.grid, args.grid],
        "xlim": xlim,
        "ylim": ylim,
        "period": float(cycle.period),
        "status": pm.summary(),
        "seconds": pm.meta["seconds"],
        "processes": pm.meta["processes"],
        "files": ["isochrons.png", "phase_surface.png", "phase_map.npz"],
    }
    with open(os.path.join(args.out, "summary.json"), "w") as f:
        f.write(dump_json(summary))
    print(
        json.dumps(
            {"out": args.out, "status": pm.summary(), "seconds": round(pm.meta["seconds"], 3)}
        )
    )
    return 0


def _start_processes(args, jp, CLIError) -> int:
    """Initialise jax.distributed when asked (before any JAX work); return this process's rank."""
    explicit = [args.coordinator, args.num_processes, args.process_id]
    if not args.distributed and all(v is None for v in explicit):
        return 0
    if not args.distributed and any(v is None for v in explicit):
        raise CLIError(
            "--coordinator, --num-processes and --process-id go together (or use --distributed)"
        )
    if args.num_processes is not None and args.num_processes < 1:
        raise CLIError(f"--num-processes must be >= 1, got {args.num_processes}")
    if args.process_id is not None and not 0 <= args.process_id < args.num_processes:
        raise CLIError(f"--process-id must be in [0, {args.num_processes}), got {args.process_id}")
    rank, _ = jp.distributed_initialize(args.coordinator, args.num_processes, args.process_id)
    return rank
