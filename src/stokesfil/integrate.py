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
A step whose iteration ends above the tolerance is *refused* (it is kept, but counted);
``max_refused_steps`` refusals in a row raise StepRefused.

Saved frames fall on the grid t_k = k * save_every. When save_every is not a whole number of
steps, dt is reduced to the largest value that makes it one (the step actually used is
reported in the run statistics).

Robustness (docs/robustness.md): the state of a stepper is a plain dict
(``state_dict()`` / ``from_state(model, state)``) that the step loop hands to a checkpoint
callback; a run resumed from it continues bit for bit. The loop stops cleanly, after the
current step, when a StopFlag is raised (e.g. by SIGINT/SIGTERM through
``stop_on_signals``), and stops with status "failed" on the safeguards: non-finite state,
singular step matrix, refused steps, length error and near self-contact.
"""

from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # the loop needs only the model's methods; keep this module light
    from stokesfil.discretize import Chebyshev
    from stokesfil.physics.filament import FilamentModel

FrameCallback = Callable[[float, np.ndarray, np.ndarray, float], None]
ProgressCallback = Callable[[float, float], None]
CheckpointCallback = Callable[[dict], None]


# --------------------------------------------------------------------------------------------
# Failures and stop requests
# --------------------------------------------------------------------------------------------


class RunFailure(RuntimeError):
    """A detected failure that stops a run; the message is the reason (one line)."""

    kind = "failure"


class NonFiniteState(RunFailure):
    """Positions or tension became NaN or infinite."""

    kind = "non-finite"


class SingularStep(RunFailure):
    """The linear system of a step could not be solved."""

    kind = "singular"


class LengthErrorExceeded(RunFailure):
    """The length error of a saved frame is above the configured bound."""

    kind = "length-error"


class SelfContact(RunFailure):
    """Two non-neighbouring parts of the filament came closer than the contact distance."""

    kind = "self-contact"


class StepRefused(RunFailure):
    """The stepper refused too many steps in a row (its acceptance test kept failing).

    For BDF2Stepper a step is refused when its geometry iteration does not reach
    ``strain_tol``; an adaptive stepper raises it when its error controller gives up.
    """

    kind = "step-refused"


class StopFlag:
    """A request to stop after the current step; set by a signal handler or by anyone."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._reason: str | None = None

    def request(self, reason: str = "stop requested") -> None:
        """Ask the loop to stop (checkpoint, status "interrupted")."""
        self._reason = reason

    @property
    def reason(self) -> str | None:
        """Why the stop was requested ("SIGINT", "SIGTERM", ...), or None."""
        if self.signum is not None:
            try:
                return signal.Signals(self.signum).name
            except ValueError:  # pragma: no cover
                return f"signal {self.signum}"
        return self._reason

    def __bool__(self) -> bool:
        return self.signum is not None or self._reason is not None


@contextlib.contextmanager
def stop_on_signals(
    signals: tuple[int, ...] = (signal.SIGINT, signal.SIGTERM),
) -> Iterator[StopFlag]:
    """Within the block, SIGINT/SIGTERM only set the yielded StopFlag (checked between steps).

    A second SIGINT raises KeyboardInterrupt at once (the way out of a step that hangs).
    Previous handlers are restored on exit. Outside the main thread nothing is installed.
    """
    flag = StopFlag()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum: int, frame: object) -> None:
        if flag.signum is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        flag.signum = signum  # no other work inside the handler

    previous = {sig: signal.signal(sig, handler) for sig in signals}
    try:
        yield flag
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


@dataclass(frozen=True)
class Safeguards:
    """Failure criteria of a run (the config keys are in brackets; see docs/robustness.md).

    max_length_error: largest allowed length error of a saved frame [numerics.max_length_error].
    contact_distance: near self-contact distance in units of L, 0 = no check
        [numerics.contact_distance times physics.eps, i.e. given in diameters there].
    contact_diameters: the same in diameters (for messages only).
    max_refused_steps: refused steps in a row that stop the run, None = never
        [numerics.max_unconverged_steps].
    Non-finite positions or tension always stop a run.
    """

    max_length_error: float = math.inf
    contact_distance: float = 0.0
    contact_diameters: float = 0.0
    max_refused_steps: int | None = None


# --------------------------------------------------------------------------------------------
# Near self-contact
# --------------------------------------------------------------------------------------------


class ContactMonitor:
    """Minimum distance between points of the centreline that are far apart in arclength.

    Near contact means |x(s) - x(s')| < d for some |s - s'| >= gap (default gap = 1.5 d, so
    that a straight filament never qualifies). Exact up to d / 16:

    1. Local part: by Schur's comparison theorem a curve with curvature <= kappa has
       |x(s) - x(s')| >= (2 / kappa) sin(kappa l / 2) for arclength l <= pi / kappa, so
       pairs with gap <= |s - s'| <= pi / kappa are at least chord(gap) apart (if that is
       below d the filament is bent to a radius of about d and that is reported instead).
    2. Far part, |s - s'| > pi / kappa: uniform samples with spacing h give lower bounds
       |x_i - x_j| - v h for whole arc pairs (v = max |x_s|); the pairs whose bound is below
       d are subdivided 8 x 8 until a sampled pair is closer than d (contact) or no pair
       can be (none), down to a spacing of d / 16. There are at least 4 N samples, more
       when pi / kappa is close to gap, at most max_samples: a radius of curvature below
       about (gap + 3 / max_samples) / pi somewhere (never met in a resolved run) makes the
       far part best-effort only.

    kappa and v come from the spectral interpolant, with a 25 % (curvature) and 2 % (speed)
    safety margin. The cost is O((4 N)^2) per call plus the refinement near contact.
    """

    max_samples = 2048
    max_candidates = 1024

    def __init__(self, cheb: Chebyshev, distance: float, gap: float | None = None):
        self.cheb = cheb
        self.distance = float(distance)
        self.gap = 1.5 * self.distance if gap is None else float(gap)
        self._d1 = cheb.derivative(1)
        self._d2 = cheb.derivative(2)
        self._samples: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def _sampling(self, m: int) -> tuple[np.ndarray, np.ndarray]:
        if m not in self._samples:
            u = (np.arange(m) + 0.5) / m
            self._samples[m] = (u, self.cheb.interpolation_matrix(u))
        return self._samples[m]

    def find(self, x: np.ndarray) -> tuple[float, float, float] | None:
        """(distance, s1, s2) of a near contact of the shape x: (N, d), or None."""
        d_c, gap = self.distance, self.gap
        if d_c <= 0.0:
            return None
        n = x.shape[0]
        u, interp = self._sampling(max(4 * n, 64))
        xs = self._d1 @ x
        xss = self._d2 @ x
        speed = np.concatenate([np.linalg.norm(xs, axis=1), np.linalg.norm(interp @ xs, axis=1)])
        curv = (
            np.concatenate([np.linalg.norm(xss, axis=1), np.linalg.norm(interp @ xss, axis=1)])
            / np.maximum(speed, 1e-12) ** 2
        )
        v_max, v_min = 1.02 * speed.max(), 0.98 * speed.min()
        kappa = 1.25 * curv.max() + 1e-12
        # 1. local part (Schur)
        half = min(0.5 * kappa * v_min * gap, 0.5 * math.pi)
        chord = 2.0 * math.sin(half) / kappa
        if chord < d_c:
            where = np.concatenate([self.cheb.s, u])[int(np.argmax(curv))]
            return chord, max(0.0, where - 0.5 * gap), min(1.0, where + 0.5 * gap)
        s_local = math.pi / (kappa * v_max)
        if s_local >= 1.0:
            return None
        # 2. far part: arc pairs at least gap + h apart; the pairs closer than gap + 3 h
        # are left to the local part, so 3 h <= s_local - gap (unless max_samples binds)
        room = s_local - gap
        m = max(4 * n, 64, math.ceil(3.0 / room) + 1 if room > 0 else self.max_samples)
        m = min(m, self.max_samples)
        u, interp = self._sampling(m)
        h = 1.0 / m
        k_min = math.ceil((gap + h) * m - 1e-9)
        if k_min >= m:
            return None
        pts = interp @ x
        i, j = np.triu_indices(m, k_min)
        dist = np.linalg.norm(pts[i] - pts[j], axis=1)
        cand = dist - v_max * h < d_c
        s1, s2, dist = u[i[cand]], u[j[cand]], dist[cand]
        sub = (np.arange(8) - 3.5) / 8.0
        while s1.size:
            hit = np.flatnonzero(dist < d_c)
            if hit.size:
                best = hit[np.argmin(dist[hit])]
                return float(dist[best]), float(s1[best]), float(s2[best])
            if h <= d_c / 16.0:
                return None
            if s1.size > self.max_candidates:
                keep = np.argpartition(dist, self.max_candidates)[: self.max_candidates]
                s1, s2 = s1[keep], s2[keep]
            h /= 8.0
            a = np.clip(s1[:, None] + sub[None, :] * 8.0 * h, 0.0, 1.0)  # (c, 8)
            b = np.clip(s2[:, None] + sub[None, :] * 8.0 * h, 0.0, 1.0)
            c = a.shape[0]
            pa = (self.cheb.interpolation_matrix(a.ravel()) @ x).reshape(c, 8, 1, -1)
            pb = (self.cheb.interpolation_matrix(b.ravel()) @ x).reshape(c, 1, 8, -1)
            dd = np.linalg.norm(pa - pb, axis=-1)  # (c, 8, 8)
            keep = dd - v_max * h < d_c
            ci, ai, bi = np.nonzero(keep)
            s1, s2, dist = a[ci, ai], b[ci, bi], dd[ci, ai, bi]
        return None


# --------------------------------------------------------------------------------------------
# Stepper
# --------------------------------------------------------------------------------------------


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

    scheme = "bdf2"
    strain_tol = 1e-8
    max_geometry_iterations = 4
    max_refused_steps: int | None = None

    def __init__(self, model: FilamentModel, x0: np.ndarray, dt: float, t0: float = 0.0):
        self.model = model
        self.dt = float(dt)
        self.t = float(t0)
        self.x = np.array(x0, dtype=float)
        self.x_prev: np.ndarray | None = None
        self.tension = model.instantaneous(self.x)[1]
        self.steps = 0
        self.solves = 0
        self.strain = 0.0  # collocation strain after the last step
        self.refusals = 0  # refused steps in a row (geometry iteration not converged)

    def step(self) -> None:
        """Advance by one step of size dt (raises StepRefused, see max_refused_steps)."""
        model, dt = self.model, self.dt
        if self.x_prev is None:
            a0, history, x_star = 1.0 / dt, self.x / dt, self.x
        else:
            a0 = 1.5 / dt
            history = (4.0 * self.x - self.x_prev) / (2.0 * dt)
            x_star = 2.0 * self.x - self.x_prev
        converged = False
        for _ in range(self.max_geometry_iterations + 1):
            x_new, tension = model.implicit(x_star, a0, history)
            self.solves += 1
            strain = model.collocation_strain(x_new)
            if strain <= self.strain_tol:
                converged = True
                break
            x_star = x_new
        self.x_prev, self.x = self.x, x_new
        self.tension = tension
        self.steps += 1
        self.t += dt
        self.strain = strain
        self.refusals = 0 if converged else self.refusals + 1
        limit = self.max_refused_steps
        if limit is not None and self.refusals >= limit:
            raise StepRefused(
                f"the geometry iteration did not converge for {self.refusals} steps in a row "
                f"(strain {strain:.3g} > {self.strain_tol:g} after "
                f"{self.max_geometry_iterations} iterations; limit "
                f"numerics.max_unconverged_steps = {limit}) at t = {self.t:.6g}"
            )

    def state_dict(self) -> dict[str, Any]:
        """Complete state (copies): arrays x, x_prev (None before the first step), tension,
        and scalars scheme, t, dt, steps, solves, strain, refusals."""
        return {
            "scheme": self.scheme,
            "t": self.t,
            "dt": self.dt,
            "steps": self.steps,
            "solves": self.solves,
            "strain": self.strain,
            "refusals": self.refusals,
            "x": self.x.copy(),
            "x_prev": None if self.x_prev is None else self.x_prev.copy(),
            "tension": self.tension.copy(),
        }

    @classmethod
    def from_state(cls, model: FilamentModel, state: dict) -> BDF2Stepper:
        """A stepper continuing exactly from ``state_dict()`` output (extra keys ignored)."""
        if state.get("scheme") != cls.scheme:
            raise ValueError(f"state of scheme {state.get('scheme')!r}, expected {cls.scheme!r}")
        x = np.array(state["x"], dtype=float)
        if x.ndim != 2 or x.shape[0] != model.n or x.shape[1] not in (2, 3):
            raise ValueError(f"state x has shape {x.shape}, expected ({model.n}, 2 or 3)")
        x_prev = state.get("x_prev")
        if x_prev is not None:
            x_prev = np.array(x_prev, dtype=float)
            if x_prev.shape != x.shape:
                raise ValueError(f"state x_prev has shape {x_prev.shape}, expected {x.shape}")
        tension = np.array(state["tension"], dtype=float)
        if tension.shape != (model.n,):
            raise ValueError(f"state tension has shape {tension.shape}, expected ({model.n},)")
        self = cls.__new__(cls)
        self.model = model
        self.dt = float(state["dt"])
        self.t = float(state["t"])
        self.x, self.x_prev, self.tension = x, x_prev, tension
        self.steps = int(state["steps"])
        self.solves = int(state.get("solves", 0))
        self.strain = float(state.get("strain", 0.0))
        self.refusals = int(state.get("refusals", 0))
        return self


# --------------------------------------------------------------------------------------------
# The step loop
# --------------------------------------------------------------------------------------------


def restore(model: FilamentModel, state: dict, plan: StepPlan) -> BDF2Stepper:
    """The stepper of a checkpoint, checked against the plan (ValueError if inconsistent)."""
    stepper = BDF2Stepper.from_state(model, state)
    frame = state.get("frame")
    if not isinstance(frame, int) or not 0 <= frame <= plan.n_frames:
        raise ValueError(f"checkpoint frame {frame!r} is not in 0 .. {plan.n_frames}")
    if stepper.dt != plan.dt:
        raise ValueError(f"checkpoint dt = {stepper.dt!r} does not match the plan's {plan.dt!r}")
    per = plan.steps_per_frame
    if not frame * per <= stepper.steps < (frame + 1) * per:
        raise ValueError(f"checkpoint step {stepper.steps} is not within frame {frame}")
    return stepper


def run(
    model: FilamentModel,
    x0: np.ndarray | None = None,
    *,
    dt: float,
    t_end: float,
    save_every: float,
    on_frame: FrameCallback,
    progress: ProgressCallback | None = None,
    safeguards: Safeguards | None = None,
    state: dict | None = None,
    on_checkpoint: CheckpointCallback | None = None,
    checkpoint_every: int = 10,
    checkpoint_seconds: float = 30.0,
    stop: StopFlag | None = None,
) -> dict:
    """Integrate from t = 0 (or from ``state``) to t_end; on_frame(t, x (N,3), T (N,), err).

    x0: (N, 3). A planar start (z = 0 everywhere; gravity lies in the plane) is integrated
    with the exact two-dimensional reduction of the same equations (the z rows decouple and
    have the solution z = 0).

    state: a checkpoint (``BDF2Stepper.state_dict()`` plus "frame", the index of the last
    frame emitted, and "wall_time"); the loop continues from it without re-emitting frames.
    on_checkpoint(state) is called with such a dict at the start of a fresh run, every
    ``checkpoint_every`` frames or ``checkpoint_seconds`` of wall time (whichever first),
    and when ``stop`` is raised (then the loop returns with status "interrupted").
    A detected failure (RunFailure; see Safeguards) ends the loop with status "failed";
    frames emitted before it are kept, and a frame failing the length or contact test is
    emitted before the stop. Returns run statistics including "status" and "reason".
    """
    plan = StepPlan.make(dt, t_end, save_every)
    guards = safeguards if safeguards is not None else Safeguards()
    per = plan.steps_per_frame
    if state is None:
        if x0 is None:
            raise ValueError("run needs x0 or state")
        x0 = np.asarray(x0, dtype=float)
        dim = 2 if bool(np.all(x0[:, 2] == 0.0)) else 3
        stepper = BDF2Stepper(model, x0[:, :dim], plan.dt)
        frame, wall_before = 0, 0.0
    else:
        stepper = restore(model, state, plan)
        frame, wall_before = int(state["frame"]), float(state.get("wall_time", 0.0))
        dim = stepper.x.shape[1]
    stepper.max_refused_steps = guards.max_refused_steps
    contact = (
        ContactMonitor(model.cheb, guards.contact_distance) if guards.contact_distance > 0 else None
    )
    n = model.n
    start = time.perf_counter()
    counts = {"checkpoints": 0, "frames": 0}

    def emit(t: float) -> float:
        full = np.zeros((n, 3))
        full[:, :dim] = stepper.x
        err = model.length_error(stepper.x)
        on_frame(t, full, stepper.tension, err)
        counts["frames"] += 1
        return err

    def checkpoint() -> float:
        now = time.perf_counter()
        if on_checkpoint is not None:
            ckpt = stepper.state_dict()
            ckpt["frame"] = frame
            ckpt["wall_time"] = wall_before + (now - start)
            on_checkpoint(ckpt)
            counts["checkpoints"] += 1
        return now

    if state is None:
        # the t = 0 state, so that every file can be resumed; written before frame 0 so
        # that (space being allocated in time order) a file that has frame 0 has it too
        last_checkpoint = checkpoint()
        emit(0.0)
    else:
        last_checkpoint = start
    frames_since = 0
    last_report = start
    if progress is not None and frame > 0:
        progress(frame * plan.save_every, t_end)
    status, reason, kind = "completed", "", ""
    try:
        while frame < plan.n_frames:
            if stop:
                checkpoint()
                status, kind = "interrupted", "stop"
                reason = f"interrupted by {stop.reason} at t = {stepper.t:.6g}"
                break
            try:
                stepper.step()
            except np.linalg.LinAlgError as exc:
                raise SingularStep(
                    f"singular step matrix at t = {stepper.t + stepper.dt:.6g} ({exc})"
                ) from None
            if not (np.all(np.isfinite(stepper.x)) and np.all(np.isfinite(stepper.tension))):
                raise NonFiniteState(
                    f"non-finite positions or tension at t = {stepper.t:.6g} (step {stepper.steps})"
                )
            now = time.perf_counter()
            if stepper.steps == (frame + 1) * per:
                frame += 1
                t = t_end if frame == plan.n_frames else frame * plan.save_every
                err = emit(t)
                frames_since += 1
                if err > guards.max_length_error:
                    raise LengthErrorExceeded(
                        f"length error {err:.3g} > numerics.max_length_error = "
                        f"{guards.max_length_error:g} at t = {t:.6g}"
                    )
                hit = contact.find(stepper.x) if contact is not None else None
                if hit is not None:
                    raise SelfContact(
                        f"near self-contact at t = {t:.6g}: points s = {hit[1]:.4f} and "
                        f"s = {hit[2]:.4f} are {hit[0]:.3g} L apart (numerics.contact_distance"
                        f" = {guards.contact_diameters:g} diameters = "
                        f"{guards.contact_distance:.3g} L)"
                    )
                if progress is not None and (now - last_report > 0.1 or frame == plan.n_frames):
                    progress(t, t_end)
                    last_report = now
                if frame < plan.n_frames and (
                    frames_since >= checkpoint_every or now - last_checkpoint >= checkpoint_seconds
                ):
                    last_checkpoint, frames_since = checkpoint(), 0
            elif now - last_checkpoint >= checkpoint_seconds:
                last_checkpoint, frames_since = checkpoint(), 0
    except RunFailure as exc:
        status, reason, kind = "failed", " ".join(str(exc).split()), exc.kind
    wall = wall_before + (time.perf_counter() - start)
    return {
        "dt_used": plan.dt,
        "save_every_used": plan.save_every,
        "steps": stepper.steps,
        "solves": stepper.solves,
        "planar": dim == 2,
        "wall_time": wall,
        "status": status,
        "reason": reason,
        "failure": kind if status == "failed" else "",
        "t_reached": stepper.t,
        "frames_written": counts["frames"],
        "checkpoints": counts["checkpoints"],
        "resumed_from_frame": None if state is None else int(state["frame"]),
    }
