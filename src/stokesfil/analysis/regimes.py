"""Flow regimes of a run, from its diagnostics (``diagnostics.summary``).

``classify(diag, status)`` names the regime of a run; ``flat_diagnostics(diag)`` turns the
summary dict into the flat, JSON-friendly row of a table (vectors split into ``_x``, ``_y``).
Used by the sweeps (one row per case) and the regime maps.

Regimes:

- ``steady-straight``: steady (the midpoint velocity varies by <= 1e-3 relative and the
  co-moving shape by <= 1e-3 L over the last 20 % of the run) and |sag| < 1e-2 L;
- ``steady-U``: steady and |sag| >= 1e-2 L (sag: height of the ends above the midpoint);
- ``periodic``: not steady, and a recurrence period was found in the second half of the run
  (>= 3 periods, recurrence error <= 0.05, period spread <= 0.02);
- ``unsettled``: completed but neither steady nor periodic by t_end (a longer run, a
  transient, or quasi-periodic / chaotic motion);
- ``failed``: the run did not complete (error, safeguard, or invalid numerics).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

__all__ = ["DIAGNOSTIC_COLUMNS", "REGIMES", "SAG_STRAIGHT", "classify", "flat_diagnostics"]

#: The regimes, in the order used by tables and maps ("group": a run of many fibres, which
#: the single-fibre regimes do not classify).
REGIMES = ("steady-straight", "steady-U", "periodic", "unsettled", "group", "failed")
#: |sag| (in L) below which a steady filament counts as straight.
SAG_STRAIGHT = 1e-2
#: The main flat diagnostics, in table order (the other keys of a row follow them).
DIAGNOSTIC_COLUMNS = (
    "t_end",
    "steady",
    "t_steady",
    "U_terminal_x",
    "U_terminal_y",
    "speed",
    "sag",
    "theta_final",
    "periodic",
    "period",
    "period_err",
    "drift_per_period",
    "drift_slope",
    "U_mean_x",
    "U_mean_y",
    "mean_speed",
    "flapping_arm",
    "max_length_error",
)


def classify(
    diag: Mapping, status: str = "completed", *, sag_straight: float = SAG_STRAIGHT
) -> str:
    """The regime of a run from its diagnostics (``diagnostics.summary``); see REGIMES.

    steady and |sag| < sag_straight -> "steady-straight"; steady -> "steady-U";
    periodic -> "periodic"; otherwise "unsettled"; a run that did not complete -> "failed".
    """
    if status != "completed":
        return "failed"
    if bool(diag.get("steady")):
        sag = float(diag.get("sag", math.nan))
        return "steady-straight" if abs(sag) < sag_straight else "steady-U"
    if bool(diag.get("periodic")):
        return "periodic"
    return "unsettled"


def flat_diagnostics(diag: Mapping) -> dict:
    """summary() dict -> flat JSON-friendly dict (vectors split into _x, _y).

    Adds mean_speed = |U_mean|. For a run that is not periodic, period and period_err are
    nan and the detector's best candidate is kept as period_candidate, period_err_candidate.
    """
    out: dict = {}
    for key, value in diag.items():
        if isinstance(value, tuple | list | np.ndarray):
            for suffix, v in zip(("_x", "_y", "_z"), value, strict=False):
                out[key + suffix] = float(v)
        elif isinstance(value, bool | np.bool_):
            out[key] = bool(value)
        elif isinstance(value, int | float | np.integer | np.floating):
            out[key] = float(value)
        else:
            out[key] = str(value)
    if "U_mean_x" in out and "U_mean_y" in out:
        out["mean_speed"] = float(math.hypot(out["U_mean_x"], out["U_mean_y"]))
    if not out.get("periodic", False):  # a best candidate only: keep it, but not as "period"
        for key in ("period", "period_err"):
            if key in out:
                out[f"{key}_candidate"] = out[key]
                out[key] = math.nan
    return out
