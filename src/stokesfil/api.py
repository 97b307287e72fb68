"""The public face: ``simulate(config) -> Result`` and ``load(path) -> Result``."""

from __future__ import annotations

import os
from collections.abc import Callable

import numpy as np

from stokesfil import config as cfgmod
from stokesfil import integrate
from stokesfil.initial import initial_shape
from stokesfil.physics.filament import FilamentModel, FilamentParams
from stokesfil.result import Result

__all__ = ["build_model", "check_mobility", "load", "simulate"]


def filament_params(config: dict) -> FilamentParams:
    """FilamentParams from the [physics] section of a resolved configuration."""
    p = config["physics"]
    return FilamentParams(
        beta=float(p["beta"]),
        eps=float(p["eps"]),
        mobility=p["mobility"],
        profile=p["profile"],
        weight=p["weight"],
        stiffness=p["stiffness"],
        gravity=bool(p["gravity"]),
        end_cap=float(p.get("end_cap", FilamentParams.end_cap)),
    )


def build_model(config: dict, n: int | None = None) -> FilamentModel:
    """The discrete filament model for a resolved configuration (n overrides numerics.n)."""
    n = int(config["numerics"]["n"] if n is None else n)
    try:
        return FilamentModel(filament_params(config), n)
    except ValueError as exc:  # physically inconsistent combination of profiles
        raise cfgmod.ConfigError(str(exc)) from None


def check_mobility(config: dict, model: FilamentModel, x: np.ndarray) -> float:
    """Smallest eigenvalue of the discrete mobility at shape x; ConfigError if not positive.

    Slender-body theory is ill-posed on scales below the filament radius, and Chebyshev nodes
    (spaced ~2.5 / N^2 near the ends) resolve such scales when N is large for the given eps.
    """
    lam = model.min_mobility_eigenvalue(x)
    if lam > 0.0:
        return lam
    n = model.n
    best = None
    for m in range(n - 2, 7, -2):
        trial = build_model(config, m)
        xs = initial_shape(trial.s, {"shape": "straight", "theta0": 0.0})[:, :2]
        if trial.min_mobility_eigenvalue(xs) > 0.0:
            best = m
            break
    p = config["physics"]
    hint = f"use numerics.n <= {best}" if best else "use a smaller physics.eps"
    raise cfgmod.ConfigError(
        f"numerics.n = {n} is too fine for physics.eps = {p['eps']:g} "
        f"(profile {p['profile']}, mobility {p['mobility']}): the discrete mobility is not "
        f"positive definite (smallest eigenvalue {lam:.3g}) because slender-body theory does "
        f"not hold below the filament radius; {hint}"
    )


def simulate(
    config: dict | str | os.PathLike,
    *,
    output: str | os.PathLike | None = None,
    progress: Callable[[float, float], None] | None = None,
) -> Result:
    """Run one filament simulation.

    config: a (partial) configuration dict, or the path of a TOML file; it is resolved and
    validated (see stokesfil.config). output: optional HDF5 file, frames are appended as they
    are produced. progress(t, t_end) is called during the run.
    Returns the Result with every saved frame.
    """
    cfg = cfgmod.from_source(config)
    model = build_model(cfg)
    points = None
    if cfg["initial"]["shape"] == "file":
        points = cfgmod.load_initial_path(cfg["initial"]["path"])
    x0 = initial_shape(model.s, cfg["initial"], points)
    dim = 2 if np.all(x0[:, 2] == 0.0) else 3
    check_mobility(cfg, model, x0[:, :dim])

    frames_t: list[float] = []
    frames_x: list[np.ndarray] = []
    frames_tension: list[np.ndarray] = []
    frames_err: list[float] = []
    writer = None
    if output is not None:
        from stokesfil.io import H5Writer

        writer = H5Writer(os.fspath(output), cfg, model.s)

    def on_frame(t: float, x: np.ndarray, tension: np.ndarray, err: float) -> None:
        frames_t.append(t)
        frames_x.append(x.copy())
        frames_tension.append(tension.copy())
        frames_err.append(err)
        if writer is not None:
            writer.append(t, x, tension, err)

    status, reason = "completed", ""
    stats: dict = {}
    try:
        stats = integrate.run(
            model,
            x0,
            dt=cfg["numerics"]["dt"],
            t_end=cfg["run"]["t_end"],
            save_every=cfg["run"]["save_every"],
            on_frame=on_frame,
            progress=progress,
        )
    except KeyboardInterrupt:
        status, reason = "interrupted", "KeyboardInterrupt"
        if writer is not None:
            writer.close(status=status, reason=reason)
        raise
    except Exception as exc:
        status, reason = "failed", f"{type(exc).__name__}: {exc}"
        if writer is not None:
            writer.close(status=status, reason=reason)
        raise
    if writer is not None:
        writer.close(status=status, reason=reason, wall_time=stats.get("wall_time", np.nan))
    return Result(
        t=np.asarray(frames_t),
        s=model.s.copy(),
        x=np.asarray(frames_x),
        tension=np.asarray(frames_tension),
        length_error=np.asarray(frames_err),
        config=cfg,
        status=status,
        reason=reason,
        wall_time=stats.get("wall_time", np.nan),
        path=None if output is None else os.fspath(output),
        stats=stats,
    )


def load(path: str | os.PathLike) -> Result:
    """Read a run written by ``simulate`` / ``stokesfil run``."""
    from stokesfil.io import read

    return read(path)
