"""Time stepping: the one place that owns time.

Scheme: second-order backward differentiation (BDF2) with every term linear in the unknowns
(bending, tension, the full local + non-local mobility applied to them) implicit and the
geometry of the operators extrapolated, x* = 2 x^n - x^{n-1}:

    (3 x^{n+1} - 4 x^n + x^{n-1}) / (2 dt) = M(x*) [ B x^{n+1} + (T^{n+1} x*_s)_s + w e_g ],
    x*_s . x^{n+1}_s = (1 + |x*_s|^2) / 2          (inextensibility, see physics/filament.py).

The stiff bending term is implicit, so dt is an accuracy choice, not a stability limit.
Start-up: the first step is backward Euler (a0 = 1/dt, h = x^0/dt); its O(dt^2) local
error keeps the scheme second order overall.

Geometry iteration: after a solve, the strain at the inextensibility points equals
|x^{n+1}_s - x*_s|^2, a direct measure of how good the extrapolated geometry was. While it
exceeds ``strain_tol`` the step is re-solved with x* <- x^{n+1} (a fixed-point iteration
towards the fully implicit BDF2 point), at most ``max_geometry_iterations`` times. In smooth
phases the strain is O(dt^4) and no iteration happens; it matters in fast transients (an
initial shape that violates the free-end conditions, a start from rest, the first step).

Saved frames fall on the grid t_k = k * save_every. When save_every is not a whole number of
steps, dt is reduced to the largest value that makes it one (the step actually used is
reported in the run statistics).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from stokesfil.physics.filament import FilamentModel

FrameCallback = Callable[[float, np.ndarray, np.ndarray, float], None]
ProgressCallback = Callable[[float, float], None]


@dataclass
class StepPlan:
    """Fixed-step plan: dt actually used, steps between frames, number of frames after t=0."""

    dt: float
    steps_per_frame: int
    n_frames: int
    save_every: float

    @classmethod
    def make(cls, dt: float, t_end: float, save_every: float) -> StepPlan:
        n_frames = max(1, math.ceil(t_end / save_every - 1e-9))
        save = t_end / n_frames
        per = max(1, math.ceil(save / dt - 1e-9))
        return cls(dt=save / per, steps_per_frame=per, n_frames=n_frames, save_every=save)


class BDF2Stepper:
    """BDF2 integrator for one filament; state is (x^{n-1}, x^n), positions (N, d)."""

    strain_tol = 1e-8
    max_geometry_iterations = 4

    def __init__(self, model: FilamentModel, x0: np.ndarray, dt: float):
        self.model = model
        self.dt = float(dt)
        self.x = np.array(x0, dtype=float)
        self.x_prev: np.ndarray | None = None
        self.tension = model.instantaneous(self.x)[1]
        self.steps = 0
        self.solves = 0

    def step(self) -> None:
        """Advance by one step of size dt."""
        model, dt = self.model, self.dt
        if self.x_prev is None:
            a0, history, x_star = 1.0 / dt, self.x / dt, self.x
        else:
            a0 = 1.5 / dt
            history = (4.0 * self.x - self.x_prev) / (2.0 * dt)
            x_star = 2.0 * self.x - self.x_prev
        for _ in range(self.max_geometry_iterations + 1):
            x_new, tension = model.implicit(x_star, a0, history)
            self.solves += 1
            if model.collocation_strain(x_new) <= self.strain_tol:
                break
            x_star = x_new
        self.x_prev, self.x = self.x, x_new
        self.tension = tension
        self.steps += 1


def run(
    model: FilamentModel,
    x0: np.ndarray,
    *,
    dt: float,
    t_end: float,
    save_every: float,
    on_frame: FrameCallback,
    progress: ProgressCallback | None = None,
) -> dict:
    """Integrate from t = 0 to t_end, calling on_frame(t, x (N,3), T (N,), length_error).

    x0: (N, 3). A planar start (z = 0 everywhere; gravity lies in the plane) is integrated
    with the exact two-dimensional reduction of the same equations (the z rows decouple and
    have the solution z = 0). Returns run statistics.
    """
    plan = StepPlan.make(dt, t_end, save_every)
    x0 = np.asarray(x0, dtype=float)
    planar = bool(np.all(x0[:, 2] == 0.0))
    dim = 2 if planar else 3
    n = x0.shape[0]

    def emit(t: float, x: np.ndarray, tension: np.ndarray) -> None:
        full = np.zeros((n, 3))
        full[:, :dim] = x
        on_frame(t, full, tension, model.length_error(x))

    stepper = BDF2Stepper(model, x0[:, :dim], plan.dt)
    emit(0.0, stepper.x, stepper.tension)
    start = time.perf_counter()
    last_report = start
    for k in range(1, plan.n_frames + 1):
        for _ in range(plan.steps_per_frame):
            stepper.step()
        if not np.all(np.isfinite(stepper.x)):
            raise FloatingPointError(f"non-finite positions at t = {k * plan.save_every:.6g}")
        t = t_end if k == plan.n_frames else k * plan.save_every
        emit(t, stepper.x, stepper.tension)
        if progress is not None:
            now = time.perf_counter()
            if now - last_report > 0.1 or k == plan.n_frames:
                progress(t, t_end)
                last_report = now
    wall = time.perf_counter() - start
    return {
        "dt_used": plan.dt,
        "save_every_used": plan.save_every,
        "steps": stepper.steps,
        "solves": stepper.solves,
        "planar": planar,
        "wall_time": wall,
    }
