"""Adaptive variable-step BDF2 with local error control.

Scheme (all linear terms implicit, geometry extrapolated, see integrate.py and
physics/filament.py): with steps h = t_{n+1} - t_n, h_p = t_n - t_{n-1}, w = h / h_p,

    a0 x^{n+1} - h_n = M(x*) f^{n+1},       a0  = (1 + 2w) / ((1 + w) h),
                                            h_n = (1 + w)/h x^n - w^2 / ((1 + w) h) x^{n-1},
    x* = (1 + w) x^n - w x^{n-1}            (linear extrapolation),

which is the derivative at t_{n+1} of the quadratic through (t_{n-1}, t_n, t_{n+1}); it
reduces to the constant-step BDF2 for w = 1 and is zero-stable for w < 1 + sqrt(2) (the
controller keeps w <= 2).

Local error estimate (Milne's device, derived for variable steps). For the exact solution
the quadratic interpolant's derivative at t_{n+1} is off by x''' h (h + h_p) / 6, so the
BDF2 local error is   E_c = x''' h^2 (h + h_p)^2 / (6 (2h + h_p))   (= 2/9 h^3 x''' for
w = 1). The quadratic extrapolation through (t_{n-2}, t_{n-1}, t_n) to t_{n+1} has the
error of opposite sign   E_p = x''' h (h + h_p) (h + h_p + h_pp) / 6.   Hence

    err = E_c / (E_c + E_p) * max | x^{n+1} - x_pred |           (2/11 for constant steps).

A step is accepted when err <= tol (absolute, in units of L, max over nodes and
components), and the next step is h * clip(0.9 (tol / err)^(1/3), 0.2, 2). A step whose
geometry iteration does not reach the strain tolerance is rejected and halved too. The very
first step is backward Euler with a small step h0 (no estimate); the second is BDF2 without
estimate (no quadratic predictor yet); from the third on every step is controlled.
"""

from __future__ import annotations

import numpy as np

from stokesfil.physics.filament import FilamentModel


class StepRefused(RuntimeError):
    """The controller could not find an acceptable step (too many rejections or h < h_min)."""


class AdaptiveBDF2Stepper:
    """Variable-step BDF2; positions (N, d). Use ``advance_to(t)`` to reach a time exactly."""

    strain_tol = 1e-8
    max_geometry_iterations = 4
    max_ratio = 2.0
    min_ratio = 0.2
    safety = 0.9
    max_rejections = 20  # in a row

    def __init__(
        self,
        model: FilamentModel,
        x0: np.ndarray,
        *,
        tol: float,
        dt_initial: float,
        dt_max: float,
        dt_min: float = 1e-12,
        t0: float = 0.0,
    ):
        self.model = model
        self.tol = float(tol)
        self.dt_max = float(dt_max)
        self.dt_min = float(dt_min)
        self.t = float(t0)
        self.x = np.array(x0, dtype=float)
        self.x_prev: np.ndarray | None = None
        self.x_prev2: np.ndarray | None = None
        self.h_prev = 0.0
        self.h_prev2 = 0.0
        self.h_next = min(float(dt_initial), self.dt_max)
        self.tension = model.instantaneous(self.x)[1]
        self.steps = 0
        self.rejected = 0
        self.solves = 0
        self.last_error = 0.0

    # ---------------------------------------------------------------------------------
    def _solve(self, h: float) -> tuple[np.ndarray, np.ndarray, bool]:
        """One attempted step of size h: (x^{n+1}, T^{n+1}, geometry converged)."""
        model = self.model
        if self.x_prev is None:
            a0, history, x_star = 1.0 / h, self.x / h, self.x
        else:
            w = h / self.h_prev
            a0 = (1.0 + 2.0 * w) / ((1.0 + w) * h)
            history = ((1.0 + w) / h) * self.x - (w * w / ((1.0 + w) * h)) * self.x_prev
            x_star = (1.0 + w) * self.x - w * self.x_prev
        converged = False
        for _ in range(self.max_geometry_iterations + 1):
            x_new, tension = model.implicit(x_star, a0, history)
            self.solves += 1
            if model.collocation_strain(x_new) <= self.strain_tol:
                converged = True
                break
            x_star = x_new
        return x_new, tension, converged

    def _error(self, h: float, x_new: np.ndarray) -> float:
        """Estimated local error of the BDF2 step (0 when no quadratic predictor exists)."""
        if self.x_prev2 is None:
            return 0.0
        hp, hpp = self.h_prev, self.h_prev2
        # quadratic extrapolation through (t-hp-hpp, t-hp, t) to t+h (Lagrange form)
        t2, t1, t0, tn = -(hp + hpp), -hp, 0.0, h
        l0 = (tn - t1) * (tn - t2) / ((t0 - t1) * (t0 - t2))
        l1 = (tn - t0) * (tn - t2) / ((t1 - t0) * (t1 - t2))
        l2 = (tn - t0) * (tn - t1) / ((t2 - t0) * (t2 - t1))
        x_pred = l0 * self.x + l1 * self.x_prev + l2 * self.x_prev2
        e_c = h * h * (h + hp) ** 2 / (6.0 * (2.0 * h + hp))
        e_p = h * (h + hp) * (h + hp + hpp) / 6.0
        return float(e_c / (e_c + e_p) * np.max(np.abs(x_new - x_pred)))

    def step(self, h_limit: float = np.inf) -> float:
        """Take one accepted step of size <= h_limit; return the step size used."""
        rejections = 0
        proposal = self.h_next
        h = min(proposal, h_limit)
        landing = h < proposal
        while True:
            if h < self.dt_min:
                raise StepRefused(
                    f"time step fell below {self.dt_min:g} at t = {self.t:.6g} "
                    f"(estimated error {self.last_error:.3g}, tolerance {self.tol:g})"
                )
            if self.x_prev is not None:
                h = min(h, (1.0 + np.sqrt(2.0) - 1e-3) * self.h_prev)  # zero-stability
            x_new, tension, converged = self._solve(h)
            err = self._error(h, x_new) if converged else np.inf
            finite = bool(np.all(np.isfinite(x_new)))
            if converged and finite and err <= self.tol:
                break
            rejections += 1
            self.rejected += 1
            self.last_error = err
            if rejections > self.max_rejections:
                raise StepRefused(
                    f"{rejections} step rejections in a row at t = {self.t:.6g} "
                    f"(h = {h:.3g}, estimated error {err:.3g}, tolerance {self.tol:g})"
                )
            if np.isfinite(err) and err > 0:
                h *= max(self.min_ratio, self.safety * (self.tol / err) ** (1.0 / 3.0))
            else:
                h *= 0.5
        # accept
        self.last_error = err
        self.x_prev2, self.x_prev, self.x = self.x_prev, self.x, x_new
        self.h_prev2, self.h_prev = self.h_prev, h
        self.tension = tension
        self.t += h
        self.steps += 1
        if self.x_prev2 is None:  # start-up: grow gently until the estimate is available
            factor = self.max_ratio
        elif err == 0.0:
            factor = self.max_ratio
        else:
            factor = min(
                self.max_ratio,
                max(self.min_ratio, self.safety * (self.tol / err) ** (1.0 / 3.0)),
            )
        self.h_next = min(self.dt_max, h * factor)
        if landing and rejections == 0:  # shortened only to land on a frame time
            self.h_next = min(self.dt_max, max(self.h_next, proposal))
        return h

    def advance_to(self, t_target: float) -> None:
        """Step until t == t_target exactly (the last steps are shortened to land on it)."""
        while t_target - self.t > 1e-12 * max(1.0, abs(t_target)):
            remaining = t_target - self.t
            h = self.h_next
            if remaining <= h * (1.0 + 1e-9):
                h = remaining
            elif remaining < 2.0 * h:
                h = 0.5 * remaining
            self.step(h_limit=h)
        self.t = float(t_target)
