"""The stokesfil HDF5 output format: one file per run, frames appended as they are produced.

Layout (all float64)::

    /t            (nt,)       saved times, t* = t |F_G| / (8 pi mu L^2)   [resizable]
    /s            (N,)        arclength of the nodes, in units of L
    /x            (nt, N, 3)  centreline positions, in units of L          [resizable]
    /tension      (nt, N)     tension, in units of |F_G|                   [resizable]
    /length_error (nt,)       max_i | |x_s(s_i)| - 1 |                     [resizable]

Root attributes: ``config`` (resolved configuration as JSON, sorted keys),
``stokesfil_version``, ``status`` ("running", "completed", "failed", "interrupted"),
``reason``, ``created`` (ISO 8601), ``wall_time`` (seconds, written at close) and
``format_version``. Each dataset has ``units``, ``dims`` and ``description`` attributes.

Each append writes ``t`` last and flushes, so the length of ``t`` is the number of
complete frames even in the file of a killed run; readers truncate the other datasets to it.
"""

from __future__ import annotations

import json
import math
import os
import time
from datetime import datetime

import h5py
import numpy as np

from stokesfil.result import Result

FORMAT_VERSION = 1
STATUSES = ("running", "completed", "failed", "interrupted")

_LENGTH = "L (filament length)"
_TIME = "t* = t |F_G| / (8 pi mu L^2)"
_DATASETS = {
    # name: (dims, units, description)
    "t": ("time", _TIME, "saved times"),
    "s": ("node", _LENGTH, "arclength of the Chebyshev nodes, in [0, 1]"),
    "x": ("time,node,xyz", _LENGTH, "centreline positions"),
    "tension": ("time,node", "|F_G|", "tension T(s), T > 0 pulls"),
    "length_error": ("time", "1 (dimensionless)", "max over nodes of | |x_s| - 1 |"),
}
_REQUIRED_ATTRS = ("config", "stokesfil_version")


def _json_default(obj: object) -> object:
    """JSON fallback for numpy scalars/arrays and paths in a configuration."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def _version() -> str:
    from stokesfil import __version__  # lazy: avoids an import cycle through the package

    return str(__version__)


def _h5file(path: str, mode: str) -> h5py.File:
    """h5py.File without HDF5 file locking (when the library supports switching it off)."""
    try:
        return h5py.File(path, mode, locking=False)
    except (TypeError, ValueError):  # pragma: no cover - old h5py/HDF5 without locking
        return h5py.File(path, mode)


class H5Writer:
    """Create a stokesfil output file and append frames to it (also a context manager).

    On leaving a ``with`` block without an explicit ``close``, the status becomes
    "completed", "interrupted" (KeyboardInterrupt) or "failed" (other exceptions, reason =
    the exception), with wall_time = seconds since the writer was created.
    """

    def __init__(self, path: str | os.PathLike, config: dict, s: np.ndarray):
        self.path = os.fspath(path)
        parent = os.path.dirname(os.path.abspath(self.path))
        if not os.path.isdir(parent):
            raise FileNotFoundError(2, "output folder does not exist", parent)
        s = np.asarray(s, dtype=np.float64)
        if s.ndim != 1 or s.size == 0:
            raise ValueError(f"s must be a non-empty 1-D array, got shape {s.shape}")
        config_json = json.dumps(config, sort_keys=True, default=_json_default)
        self._n = int(s.size)
        self._frames = 0
        self._start = time.perf_counter()
        # no file locking, so that `stokesfil info` can read a file that is still being written
        self._file: h5py.File | None = _h5file(self.path, "w")
        try:
            f = self._file
            f.attrs["config"] = config_json
            f.attrs["stokesfil_version"] = _version()
            f.attrs["format_version"] = FORMAT_VERSION
            f.attrs["status"] = "running"
            f.attrs["reason"] = ""
            f.attrs["created"] = datetime.now().astimezone().isoformat(timespec="seconds")
            f.attrs["wall_time"] = math.nan
            n = self._n
            f.create_dataset("s", data=s)
            for name, shape in (
                ("x", (n, 3)),
                ("tension", (n,)),
                ("length_error", ()),
                ("t", ()),
            ):
                f.create_dataset(
                    name,
                    shape=(0, *shape),
                    maxshape=(None, *shape),
                    chunks=(1, *shape) if shape else (256,),
                    dtype=np.float64,
                )
            for name, (dims, units, description) in _DATASETS.items():
                f[name].attrs["dims"] = dims
                f[name].attrs["units"] = units
                f[name].attrs["description"] = description
            f.flush()
        except BaseException:
            self._file.close()
            self._file = None
            raise

    @property
    def n_frames(self) -> int:
        """Number of frames appended so far."""
        return self._frames

    @property
    def closed(self) -> bool:
        """True once close() has run."""
        return self._file is None

    def append(self, t: float, x: np.ndarray, tension: np.ndarray, length_error: float) -> None:
        """Append one frame (x (N, 3), tension (N,)) and flush; ``t`` is written last."""
        if self._file is None:
            raise ValueError(f"{self.path}: writer is closed")
        n = self._n
        x = np.asarray(x, dtype=np.float64)
        tension = np.asarray(tension, dtype=np.float64)
        if x.shape != (n, 3):
            raise ValueError(f"x must have shape ({n}, 3), got {x.shape}")
        if tension.shape != (n,):
            raise ValueError(f"tension must have shape ({n},), got {tension.shape}")
        k = self._frames
        f = self._file
        for name, value in (
            ("x", x),
            ("tension", tension),
            ("length_error", float(length_error)),
            ("t", float(t)),
        ):
            f[name].resize(k + 1, axis=0)
            f[name][k] = value
        f.flush()
        self._frames = k + 1

    def close(self, status: str = "completed", reason: str = "", wall_time: float = math.nan):
        """Record the final status, reason and wall time, and close the file (idempotent)."""
        if status not in STATUSES:
            raise ValueError(f"status = {status!r}: must be one of {', '.join(STATUSES)}")
        if self._file is None:
            return
        f = self._file
        try:
            f.attrs["status"] = status
            f.attrs["reason"] = str(reason)
            f.attrs["wall_time"] = float(wall_time)
            f.flush()
        finally:
            f.close()
            self._file = None

    def __enter__(self) -> H5Writer:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._file is None:
            return
        wall = time.perf_counter() - self._start
        if exc_type is None:
            self.close("completed", "", wall)
        elif issubclass(exc_type, KeyboardInterrupt):
            self.close("interrupted", "KeyboardInterrupt", wall)
        else:
            message = " ".join(str(exc).split())
            reason = f"{exc_type.__name__}: {message}" if message else exc_type.__name__
            self.close("failed", reason, wall)

    def __del__(self):  # pragma: no cover - best effort, leaves status "running"
        f = getattr(self, "_file", None)
        if f is not None:
            try:
                f.close()
            except Exception:
                pass


# --------------------------------------------------------------------------------------------
# Reading
# --------------------------------------------------------------------------------------------


def _not_ours(path: str, why: str) -> ValueError:
    why = " ".join(str(why).split())
    return ValueError(f"{path}: not a stokesfil output file ({why})")


def _text(value: object) -> str:
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if isinstance(value, np.ndarray) and value.shape == ():
        return _text(value.item())
    return str(value)


def _load(path: str | os.PathLike, arrays: bool = True) -> tuple[Result, dict]:
    """Read a file into a Result (x and tension empty if not ``arrays``) plus raw attributes."""
    path = os.fspath(path)
    with open(path, "rb"):  # FileNotFoundError / PermissionError / IsADirectoryError as is
        pass
    try:
        f = _h5file(path, "r")
    except OSError as exc:
        raise _not_ours(path, f"not an HDF5 file: {exc}") from None
    with f:
        missing = [a for a in _REQUIRED_ATTRS if a not in f.attrs]
        missing += [d for d in _DATASETS if not isinstance(f.get(d), h5py.Dataset)]
        if missing:
            raise _not_ours(path, "missing " + ", ".join(missing))
        attrs = {k: f.attrs[k] for k in f.attrs}
        try:
            config = json.loads(_text(attrs["config"]))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise _not_ours(path, f"config attribute is not JSON: {exc}") from None
        if not isinstance(config, dict):
            raise _not_ours(path, "config attribute is not a JSON object")
        try:
            t = np.asarray(f["t"][()], dtype=np.float64)
            s = np.asarray(f["s"][()], dtype=np.float64)
            n = min(len(t), *(f[d].shape[0] for d in ("x", "tension", "length_error")))
            length_error = np.asarray(f["length_error"][:n], dtype=np.float64)
            if arrays:
                x = np.asarray(f["x"][:n], dtype=np.float64)
                tension = np.asarray(f["tension"][:n], dtype=np.float64)
            else:
                x = np.empty((0, s.size, 3))
                tension = np.empty((0, s.size))
        except (OSError, ValueError, TypeError, IndexError) as exc:
            raise _not_ours(path, f"unreadable datasets: {exc}") from None
        t = t[:n]
    status = _text(attrs.get("status", "running"))
    try:
        wall_time = float(attrs.get("wall_time", math.nan))
    except (TypeError, ValueError):
        wall_time = math.nan
    result = Result(
        t=t,
        s=s,
        x=x,
        tension=tension,
        length_error=length_error,
        config=config,
        status=status,
        reason=_text(attrs.get("reason", "")),
        wall_time=wall_time,
        path=path,
    )
    return result, attrs


def read(path: str | os.PathLike) -> Result:
    """Read all complete frames of a stokesfil output file (also of a killed run)."""
    return _load(path)[0]


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(value)


def _config_lines(config: dict) -> list[str]:
    lines = []
    for key, value in config.items():
        if isinstance(value, dict):
            lines += [f"    {key}.{k} = {_toml_value(v)}" for k, v in value.items()]
        else:
            lines.append(f"    {key} = {_toml_value(value)}")
    return lines


def describe(path: str | os.PathLike) -> str:
    """Multi-line human-readable summary of an output file (for ``stokesfil info``)."""
    result, attrs = _load(path, arrays=False)
    nt = len(result.t)
    status = result.status + (f" ({result.reason})" if result.reason else "")
    if result.status == "running":
        status += " - not closed: still running, or killed"
    finite = result.length_error[np.isfinite(result.length_error)]
    rows = [
        ("file", result.path),
        ("stokesfil version", _text(attrs["stokesfil_version"])),
        ("created", _text(attrs.get("created", "?"))),
        ("status", status),
        ("frames", str(nt)),
        ("time range", f"{result.t[0]:.6g} .. {result.t[-1]:.6g} t*" if nt else "(no frames)"),
        ("nodes N", str(result.s.size)),
        ("max length error", f"{finite.max():.3e}" if finite.size else "n/a"),
        (
            "wall time",
            f"{result.wall_time:.3f} s" if math.isfinite(result.wall_time) else "n/a",
        ),
    ]
    width = max(len(k) for k, _ in rows)
    lines = [f"{k:<{width}} : {v}" for k, v in rows]
    lines.append("config:")
    lines += _config_lines(result.config)
    return "\n".join(lines)


__all__ = ["FORMAT_VERSION", "STATUSES", "H5Writer", "describe", "read"]
