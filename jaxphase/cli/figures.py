"""``jaxphase figures``: regenerate the paper's figures (PNG) and an index of their numbers."""

from __future__ import annotations


def add_parser(sub):
    from ._spec import FIGURES

    p = sub.add_parser(
        "figures",
        help="regenerate the paper's figures as PNGs, with figures.json listing their numbers",
        description=(
            "Regenerate the figures of the paper that jaxphase reproduces "
            f"({', '.join(n for n in FIGURES if n.startswith('fig'))}, and 'diffusion' for the "
            "abstract's phase-diffusion claim) as DIR/<name>.png, and DIR/figures.json with the "
            "numbers "
            "each figure shows and its wall time. A figure that fails is reported in one line "
            "and the others still run; the exit code is 1 if any failed."
        ),
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    p.add_argument(
        "--quick",
        action="store_true",
        help="small grids and ensembles, for CI (measured on this project's 2-core machine: "
        "90 s with an empty compilation cache, 20 s with a warm one; see "
        "benchmarks/results/latency_figures.md)",
    )
    p.add_argument(
        "--only",
        default=None,
        metavar="NAMES",
        help="comma-separated figure names, e.g. --only fig5,fig7a (default: all)",
    )
    p.set_defaults(func=run, check=check)
    return p


def _only(args) -> list[str] | None:
    import sys

    from . import CLIError
    from ._spec import FIGURES, closest

    # Before JAX (the pre-check) the names come from the CLI's table; in a process that has the
    # gallery loaded already, from the gallery itself (the table's source: tests/test_cli_args).
    gallery = sys.modules.get("jaxphase._gallery")
    if gallery is not None:
        FIGURES = tuple(gallery.FIGURES)
    if args.only is None:
        return None
    only = [s.strip() for s in args.only.split(",") if s.strip()]
    if not only:
        raise CLIError(f"--only needs at least one figure name: {', '.join(FIGURES)}")
    bad = [n for n in only if n not in FIGURES]
    if bad:
        raise CLIError(
            f"--only: unknown figure(s) {', '.join(bad)}; choose from {', '.join(FIGURES)}"
            + closest(bad[0], FIGURES)
        )
    return only


def check(args):
    from ._common import check_out_folder
    from ._spec import FIGURES

    only = _only(args)
    names = only if only is not None else list(FIGURES)
    check_out_folder(args.out, [f"{n}.png" for n in names] + ["figures.json"])


def run(args):
    from .._gallery import FIGURES, make_gallery
    from . import _progress

    only = _only(args)
    names = only if only is not None else list(FIGURES)
    _progress.say(
        f"regenerating {len(names)} figure(s){' (quick)' if args.quick else ''}: "
        f"{', '.join(names)} ({_progress.COMPILES})"
    )
    index = make_gallery(args.out, quick=args.quick, only=only)
    ran = only if only is not None else list(FIGURES)  # the index may keep older entries
    failed = [n for n in ran if index["figures"][n]["status"] != "ok"]
    n = len(ran)
    print(
        f"{n - len(failed)} of {n} figures written to {args.out} in {index['seconds']:.1f} s"
        + (f"; failed: {', '.join(failed)}" if failed else "")
    )
    return 1 if failed else 0
