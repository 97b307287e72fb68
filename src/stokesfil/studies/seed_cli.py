"""Command-line glue for ``stokesfil reproduce seed -o DIR`` and ``stokesfil plot OUT.h5 -o DIR``.

To wire into cli.py::

    from stokesfil.studies import seed_cli
    seed_cli.register(sub)                      # after sub = parser.add_subparsers(...)
    _COMMANDS.update({"reproduce": seed_cli.main, "plot": seed_cli.main})

``main(args)`` dispatches on ``args.command`` and returns the exit status: 0 success, 1 the
study or the plotting failed, 2 bad input (unknown study, unreadable file, bad folder).
Messages are single lines ``stokesfil: error: ...`` on stderr.
"""

from __future__ import annotations

import argparse
import os
import sys

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2

STUDIES = ("seed",)


def _error(message: object) -> None:
    print(f"stokesfil: error: {' '.join(str(message).split())}", file=sys.stderr, flush=True)


def register(subparsers) -> None:
    """Add the ``reproduce`` and ``plot`` sub-commands to an argparse subparsers object."""
    rep = subparsers.add_parser(
        "reproduce",
        help="re-run a published study and write a report",
        description="Re-run a study (figures, report README.md, runs/*.h5) into a folder.",
    )
    rep.add_argument("study", choices=STUDIES, help="which study (seed: the seed paper)")
    rep.add_argument("-o", "--output", default="report", metavar="DIR",
                     help="output folder (default: report/)")  # fmt: skip
    rep.add_argument(
        "--quick",
        action="store_true",
        help="tiny runs that exercise every step (smoke test, not physics)",
    )
    rep.add_argument("--workers", type=int, default=None, metavar="N",
                     help="worker processes (default: all cores)")  # fmt: skip
    rep.add_argument("-q", "--quiet", action="store_true", help="no progress lines")

    plot = subparsers.add_parser(
        "plot",
        help="draw the standard figures of a run",
        description="Draw the standard figures (PNG) of an output file written by 'run'.",
    )
    plot.add_argument("path", metavar="OUT.h5")
    plot.add_argument(
        "-o",
        "--output",
        default=None,
        metavar="DIR",
        help="output folder (default: <OUT>_figures next to the file)",
    )
    plot.add_argument("--animate", action="store_true", help="also write a GIF animation")


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``stokesfil reproduce STUDY -o DIR``."""
    if args.study not in STUDIES:
        _error(f"unknown study {args.study!r}; available: {', '.join(STUDIES)}")
        return EXIT_USAGE
    if args.workers is not None and args.workers < 1:
        _error(f"--workers = {args.workers}: must be an integer >= 1")
        return EXIT_USAGE
    out = args.output
    if os.path.exists(out) and not os.path.isdir(out):
        _error(f"output path exists and is not a folder: {out}")
        return EXIT_USAGE
    parent = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(parent):
        _error(f"output folder's parent does not exist: {parent}")
        return EXIT_USAGE
    from stokesfil.studies.seed import reproduce_seed

    quiet = getattr(args, "quiet", False)
    try:
        path = reproduce_seed(
            out,
            quick=args.quick,
            workers=args.workers,
            log=None if quiet else (lambda msg: print(msg, file=sys.stderr, flush=True)),
        )
    except KeyboardInterrupt:
        _error("interrupted")
        return 130
    except Exception as exc:
        _error(f"{type(exc).__name__}: {exc}")
        return EXIT_FAILED
    print(path)
    return EXIT_OK


def cmd_plot(args: argparse.Namespace) -> int:
    """``stokesfil plot OUT.h5 [-o DIR]``: standard figures of one run."""
    path = args.path
    if not os.path.isfile(path):
        _error(f"{path}: no such file")
        return EXIT_USAGE
    from stokesfil.api import load

    try:
        result = load(path)
    except (OSError, ValueError) as exc:
        _error(f"{path}: cannot read ({exc})")
        return EXIT_USAGE
    if len(result.t) < 2:
        _error(f"{path}: fewer than two frames, nothing to plot")
        return EXIT_USAGE
    outdir = args.output or (os.path.splitext(path)[0] + "_figures")
    if os.path.exists(outdir) and not os.path.isdir(outdir):
        _error(f"output path exists and is not a folder: {outdir}")
        return EXIT_USAGE
    from stokesfil.viz import plot_run

    try:
        files = plot_run(result, outdir, animate=getattr(args, "animate", False))
    except Exception as exc:
        _error(f"plotting failed: {type(exc).__name__}: {exc}")
        return EXIT_FAILED
    for f in files:
        print(f)
    return EXIT_OK


def main(args: argparse.Namespace) -> int:
    """Dispatch ``reproduce`` / ``plot`` parsed arguments; returns the exit status."""
    if args.command == "reproduce":
        return cmd_reproduce(args)
    if args.command == "plot":
        return cmd_plot(args)
    _error(f"seed_cli cannot handle command {args.command!r}")
    return EXIT_USAGE
