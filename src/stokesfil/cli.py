"""Command line interface: ``stokesfil run`` and ``stokesfil info``.

Exit status: 0 success, 1 the run failed (a safeguard tripped or an error; the file keeps
the data and says why), 2 bad input (configuration, paths, usage, a file that cannot be
resumed; no output file is created), 130 interrupted by SIGINT (Ctrl-C), 143 by SIGTERM.
An interrupted or killed run continues with ``stokesfil run --resume OUT.h5``.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import warnings
from collections.abc import Callable
from pathlib import Path

from stokesfil import config as cfgmod

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
EXIT_TERMINATED = 143  # 128 + SIGTERM


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _error(message: object) -> None:
    """Print ``stokesfil: error: <message>`` as one line on stderr."""
    print(f"stokesfil: error: {_one_line(message)}", file=sys.stderr, flush=True)


def _os_message(exc: OSError, path: object) -> str:
    return f"{os.fspath(path)}: {exc.strerror}" if exc.strerror else str(exc)


def _exception_message(exc: BaseException) -> str:
    text = _one_line(exc)
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


# --------------------------------------------------------------------------------------------
# run
# --------------------------------------------------------------------------------------------


def _output_path(option: str | None, name: str) -> Path:
    """The output file (``<name>.h5`` in the working directory by default); checks its folder."""
    out = Path(option) if option else Path(f"{name}.h5")
    folder = out.parent if str(out.parent) else Path(".")
    if not folder.is_dir():
        raise cfgmod.ConfigError(f"output folder does not exist: {folder}")
    if out.is_dir():
        raise cfgmod.ConfigError(f"output path is a folder: {out}")
    return out


def _progress(enabled: bool, t_end: float):
    """(tqdm bar or None, callback progress(t, t_end) or None)."""
    if not enabled:
        return None, None
    from tqdm import tqdm

    bar = tqdm(
        total=t_end,
        unit="t*",
        file=sys.stderr,
        dynamic_ncols=True,
        bar_format="{l_bar}{bar}| {n:.4g}/{total:.4g} t* [{elapsed}<{remaining}]",
    )

    def progress(t: float, t_end: float) -> None:
        step = min(float(t), float(t_end)) - bar.n
        if step > 0:
            bar.update(step)

    return bar, progress


def _theta_degrees(x_last, s) -> float:
    """Angle (degrees, in (-180, 180]) of the end-to-end vector from the +x axis."""
    import numpy as np

    head, tail = int(np.argmax(s)), int(np.argmin(s))  # s = 1 and s = 0 ends
    d = x_last[head] - x_last[tail]
    theta = math.degrees(math.atan2(float(d[1]), float(d[0])))
    return 180.0 if theta <= -180.0 else theta


def summary(result, output: str | os.PathLike) -> str:
    """Short end-of-run summary computed from a Result."""
    import numpy as np

    nt = len(result.t)
    velocity = "n/a (fewer than two frames)"
    if nt >= 2:
        try:
            mid = np.asarray(result.midpoint)
            u = (mid[-1] - mid[-2]) / (result.t[-1] - result.t[-2])
            velocity = f"Ux = {u[0]:+.6e}, Uy = {u[1]:+.6e}"
        except Exception as exc:  # summary only: never fail a finished run here
            velocity = f"n/a ({_exception_message(exc)})"
    err = np.asarray(result.length_error, dtype=float)
    err = err[np.isfinite(err)]
    wall = float(result.wall_time)
    rows = [
        ("output", os.fspath(output)),
        ("status", result.status + (f" ({result.reason})" if result.reason else "")),
        ("frames", str(nt)),
        ("final time", f"{result.t[-1]:.6g} t*" if nt else "n/a"),
        ("midpoint velocity", velocity),
        ("orientation Theta", f"{_theta_degrees(result.x[-1], result.s):.4f} deg" if nt else "n/a"),
        ("max length error", f"{err.max():.3e}" if err.size else "n/a"),
        ("wall time", f"{wall:.3f} s" if math.isfinite(wall) else "n/a"),
    ]
    return "\n".join(f"{key:<17} : {value}" for key, value in rows)


def _frames_text(result) -> str:
    nt = len(result.t)
    if nt == 0:
        return "no frames"
    return f"{nt} frames (t = {result.t[0]:.6g} .. {result.t[-1]:.6g})"


def _finish(result, out: str, stop) -> int:
    """Print the summary and map the final status to the exit code."""
    print(summary(result, out), flush=True)
    if result.status == "completed":
        return EXIT_OK
    if result.status == "interrupted":
        signum = getattr(stop, "signum", None)
        _error(
            f"run {result.reason or 'interrupted'}; {_frames_text(result)} and a checkpoint "
            f"in {out}; continue with: stokesfil run --resume {out}"
        )
        return 128 + signum if signum else EXIT_INTERRUPTED
    _error(
        f"run {result.status}: {result.reason or 'no reason given'}; "
        f"{_frames_text(result)} kept in {out}"
    )
    return EXIT_FAILED


def _solve(call, out: str, bar) -> tuple[object | None, int | None]:
    """Run ``call(stop)`` with SIGINT/SIGTERM turned into a stop request; (result, code)."""
    from stokesfil.integrate import stop_on_signals
    from stokesfil.io import FileInUseError, NotResumable

    code = None
    result = None
    stop = None
    try:
        with stop_on_signals() as stop:
            result = call(stop)
    except KeyboardInterrupt:
        if os.path.exists(out):
            _error(f"interrupted; frames saved so far are in {out}; continue with --resume")
        else:
            _error("interrupted")
        code = EXIT_INTERRUPTED
    except cfgmod.ConfigError as exc:  # e.g. the solver finds n too fine for eps
        _error(exc)
        code = EXIT_USAGE
    except FileInUseError as exc:
        _error(f"{exc.filename}: {exc.strerror}")
        code = EXIT_USAGE
    except NotResumable as exc:
        _error(exc)
        code = EXIT_USAGE
    except Exception as exc:
        where = f"; frames so far are in {out}" if os.path.exists(out) else ""
        _error(f"{_exception_message(exc)}{where}")
        code = EXIT_FAILED
    finally:
        if bar is not None:
            bar.close()
    if code is not None:
        return None, code
    return result, _finish(result, out, stop)


def _cmd_run(args: argparse.Namespace) -> int:
    if args.resume is not None:
        return _cmd_resume(args)
    preset = args.preset
    if args.config is None and preset is None:
        preset = cfgmod.DEFAULT_PRESET
    try:
        config = cfgmod.from_source(args.config, preset=preset, overrides=args.overrides)
        out = _output_path(args.output, config["name"])
    except cfgmod.ConfigError as exc:
        _error(exc)
        return EXIT_USAGE

    bar, progress = _progress(sys.stderr.isatty() and not args.quiet, config["run"]["t_end"])

    def call(stop):
        from stokesfil.api import simulate

        return simulate(config, output=str(out), progress=progress, stop=stop)

    return _solve(call, str(out), bar)[1]


def _cmd_resume(args: argparse.Namespace) -> int:
    extra = [
        flag
        for flag, given in (
            ("CONFIG.toml", args.config is not None),
            ("--preset", args.preset is not None),
            ("--set", bool(args.overrides)),
            ("-o", args.output is not None),
        )
        if given
    ]
    if extra:
        _error(
            f"--resume takes the configuration and output from the file; "
            f"do not combine it with {', '.join(extra)}"
        )
        return EXIT_USAGE
    out = args.resume
    if not os.path.isfile(out):
        _error(f"{out}: no such file to resume")
        return EXIT_USAGE
    try:
        from stokesfil.io import read

        t_end = float(read(out).config["run"]["t_end"])
    except Exception:
        t_end = 1.0  # the resume below reports what is wrong with the file
    bar, progress = _progress(sys.stderr.isatty() and not args.quiet, t_end)

    def call(stop):
        from stokesfil.api import resume

        return resume(out, progress=progress, stop=stop)

    return _solve(call, out, bar)[1]


# --------------------------------------------------------------------------------------------
# info
# --------------------------------------------------------------------------------------------


def _cmd_info(args: argparse.Namespace) -> int:
    from stokesfil.io import describe

    try:
        text = describe(args.path)
    except OSError as exc:
        _error(_os_message(exc, args.path))
        return EXIT_USAGE
    except ValueError as exc:
        _error(exc)
        return EXIT_USAGE
    print(text)
    return EXIT_OK


# --------------------------------------------------------------------------------------------
# parser
# --------------------------------------------------------------------------------------------


def _cmd_seed_study(args: argparse.Namespace) -> int:
    from stokesfil.studies import seed_cli

    return seed_cli.main(args)


def _cmd_sweep_study(args: argparse.Namespace) -> int:
    from stokesfil.studies import sweep_cli

    return sweep_cli.main(args)


_COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "run": _cmd_run,
    "info": _cmd_info,
    "reproduce": _cmd_seed_study,
    "plot": _cmd_seed_study,
    "sweep": _cmd_sweep_study,
    "regime-map": _cmd_sweep_study,
}


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser (one subparser per command)."""
    from stokesfil import __version__

    parser = argparse.ArgumentParser(
        prog="stokesfil",
        description="Elastic filament sedimenting in Stokes flow (slender-body theory).",
    )
    parser.add_argument("--version", action="version", version=f"stokesfil {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    presets = ",".join(cfgmod.PRESETS)
    run = sub.add_parser(
        "run",
        help="run a simulation and write an HDF5 file",
        description="Run a simulation. Settings: defaults < --preset < CONFIG.toml < --set.",
    )
    run.add_argument("config", nargs="?", metavar="CONFIG.toml", help="configuration file")
    run.add_argument(
        "--preset",
        metavar=f"{{{presets}}}",
        help=f"start from a preset (default {cfgmod.DEFAULT_PRESET} when no CONFIG is given)",
    )
    run.add_argument(
        "-o", "--output", metavar="OUT.h5", help="output file (default: <name>.h5 here)"
    )
    run.add_argument(
        "--set",
        dest="overrides",
        action="append",
        metavar="SECTION.KEY=VALUE",
        help="override one setting, e.g. --set physics.mobility=local (repeatable)",
    )
    run.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    run.add_argument(
        "--resume",
        metavar="OUT.h5",
        help="continue an interrupted or killed run from its last checkpoint (configuration "
        "and output are those of the file; the result is that of an uninterrupted run)",
    )

    info = sub.add_parser("info", help="summarise an output file")
    info.add_argument("path", metavar="OUT.h5")

    # studies (light modules: heavy imports happen inside their commands)
    from stokesfil.studies import seed_cli, sweep_cli

    seed_cli.register(sub)  # reproduce, plot
    sweep_cli.register(sub)  # sweep, regime-map
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``stokesfil`` command; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # usage errors (2), --help / --version (0)
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    if args.command is None:
        parser.print_usage(sys.stderr)
        _error("a command is required (see stokesfil --help)")
        return EXIT_USAGE
    try:
        with warnings.catch_warnings():
            # overflow/invalid-value warnings of numpy: the safeguards report what matters,
            # and the contract is one line on stderr
            warnings.simplefilter("ignore", RuntimeWarning)
            return _COMMANDS[args.command](args)
    except KeyboardInterrupt:  # before the run installed its handlers (or after)
        _error("interrupted")
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # e.g. `stokesfil info out.h5 | head`
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
