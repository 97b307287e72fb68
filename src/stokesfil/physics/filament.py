"""One free elastic filament: forces, mobility and the constrained linear solves.

Equations (model.md, convention: f = force per length exerted by the filament on the fluid):

    x_t = M(x) f,    M = Lambda (+ K for the non-local model),
    f   = -(beta_s x_ss)_ss + (T x_s)_s + w e_g,       e_g = (0, -1, 0),
    |x_s| = 1,      free ends: x_ss = x_sss = 0 and T = 0 at s = 0, 1.

Spatial discretisation (Chebyshev-Lobatto nodes, N values per component; T(0) = T(1) = 0
built in, so only the N - 2 interior tensions are unknowns). Rows of the implicit step, by
rectangular collocation (Driscoll & Hale) with the force balance split into the local
tangential and normal directions of the extrapolated geometry:
- normal force balance (d - 1 directions) at the N - 4 first-kind Chebyshev points, closed by
  the normal parts of x_ss = x_sss = 0 at both ends (4 (d - 1) rows);
- tangential force balance and inextensibility at the N - 1 Chebyshev-Lobatto points of
  degree N - 2 (ends included).
Why the split: the tangential parts of x_ss = 0 and x_sss = 0 at a free end follow from
inextensibility (x_s . x_ss = 0, x_s . x_sss = -|x_ss|^2); imposing them as well makes the
system singular (rank deficiency 3 for a straight rod). The tangential equation is first
order in T, so it needs N - 1 rows (N - 2 tensions and one tangential translation), and
imposing inextensibility up to the ends keeps the end nodes from developing spurious
tangential modes (with first-kind points only, the highly flexible case went unstable).

Two solves are provided.

``instantaneous``: the rate form at a given shape. Inextensibility x_s . (x_t)_s = 0 is a
linear equation for T once x_t = M f(T) is substituted:
    P2 [ x_s . D M (F_T T) ] = -P2 [ x_s . D M (B x + f_g) ],   F_T T = D (T x_s).
This is the discrete Tornberg-Shelley tension equation without the identities that assume
|x_s| = 1 (they are exact consequences of it in the continuum).

``implicit``: one step of a linearly implicit scheme
    a0 x^{n+1} - M(x*) [ B x^{n+1} + D(T^{n+1} x*_s) ] = h + M(x*) f_g,
with the geometry x* (extrapolated) frozen in M and in the tension force, and the
inextensibility imposed on the NEW positions, linearised about x*:
    x*_s . x^{n+1}_s = (1 + |x*_s|^2) / 2.
This identity gives |x^{n+1}_s|^2 - 1 = |x^{n+1}_s - x*_s|^2 exactly (at the collocation
points): the length error of every step is the square of the (small) extrapolation error,
it never accumulates, and no penalty parameter is needed. The integrator (integrate.py)
chooses a0, h and x* (BDF1/BDF2 coefficients).

Degenerate stiffness (``scheme = "weak"``, chosen automatically when beta_s vanishes at an
end, i.e. stiffness "area2" on the spheroid, EI ~ (s (1 - s))^2): the strong free-end
conditions x_ss = x_sss = 0 are then wrong (the true conditions, zero moment beta_s x_ss
and zero shear (beta_s x_ss)_s, hold for every smooth x), and collocating the force balance
at every node instead has spurious tip modes that make the step matrix singular. The weak
scheme computes the force as the exact L2 (Galerkin) projection onto the polynomials of
degree N - 1 of the weak form, in which the free-end conditions are natural:

    int v . f ds = - int beta_s x_ss . v_ss ds - int T x_s . v_s ds + int w e_g . v ds
    for all polynomials v   =>   f = Mass^-1 ( -S x - G^T T ) + w e_g,

with S_ij = int beta_s l_i'' l_j'' and Mass_ij = int l_i l_j (Lagrange basis l_j at the
nodes, Gauss-Legendre quadrature that is exact), the tension T a polynomial of degree N - 2
(N - 1 values at the degree-(N-2) Lobatto points, no end values imposed: T = 0 at the ends
is natural too and holds to spectral accuracy), and G_qj = int psi_q x*_s . l_j' ds. The
constraint is imposed weakly with the same G, G x^{n+1} = int psi_q (1 + |x*_s|^2) / 2: a
saddle-point problem in which the tension is the multiplier of the constraint. The velocity
equation a0 x - M f = h is then collocated at all N nodes. See docs/numerics.md ("Degenerate
stiffness") for the derivation and checks; for uniform stiffness both schemes converge to the
same solution (tested).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dgesv

from stokesfil.discretize import Chebyshev, lobatto_nodes
from stokesfil.physics import kernels, profiles
from stokesfil.physics.mobility import FinitePartOperator, local_mobility


@dataclass(frozen=True)
class FilamentParams:
    """Physical parameters of one filament (see config [physics])."""

    beta: float
    eps: float
    mobility: str = "nonlocal"  # "nonlocal" | "local"
    profile: str = "cylinder"  # "cylinder" | "spheroid"
    weight: str = "uniform"  # "uniform" | "area"
    stiffness: str = "uniform"  # "uniform" | "area2"
    gravity: bool = True
    end_cap: float = profiles.DEFAULT_END_CAP  # cylinder end regularisation, in radii


class MobilityNotPositive(ValueError):
    """The discrete mobility has a non-positive eigenvalue: slender-body theory is unresolved."""


class FilamentModel:
    """Static operators for one filament on n Chebyshev nodes (geometry-independent).

    scheme: "auto" (default: "weak" when the stiffness vanishes at an end, else "strong"),
    "strong" (rectangular collocation with x_ss = x_sss = 0 at the ends) or "weak" (Galerkin
    bending and tension, natural free-end conditions; see the module docstring).
    """

    def __init__(self, params: FilamentParams, n: int, scheme: str = "auto"):
        self.params = params
        self.n = n
        self.cheb = cheb = Chebyshev(n)
        self.s = cheb.s
        self.D1 = cheb.derivative(1)
        self.D2 = cheb.derivative(2)
        self.D3 = cheb.derivative(3)
        self.D4 = cheb.derivative(4)
        self.c0 = profiles.local_coefficient(self.s, params.eps, params.profile, params.end_cap)
        self.w = profiles.weight_density(self.s, params.profile, params.weight)
        self.beta_s = params.beta * profiles.stiffness_profile(
            self.s, params.profile, params.stiffness
        )
        degenerate = bool(np.any(self.beta_s[[0, -1]] <= 0.0))
        if scheme == "auto":
            scheme = "weak" if degenerate else "strong"
        if scheme not in ("strong", "weak"):
            raise ValueError(f"unknown scheme {scheme!r}")
        if scheme == "strong" and degenerate:
            raise ValueError(
                "numerics.scheme = 'strong': the stiffness vanishes at the ends (physics."
                "stiffness = 'area2' on the spheroid), so the strong free-end conditions do not "
                "apply; use numerics.scheme = 'weak' or 'auto'"
            )
        self.scheme = scheme
        # bending force f_B = B x per component: -(beta_s x_ss)_ss
        if params.stiffness == "uniform":
            self.B = -params.beta * self.D4
        else:
            self.B = -self.D2 @ (self.beta_s[:, None] * self.D2)
        self.finite_part = (
            FinitePartOperator(self.s, cheb.sign_weights, self.D1)
            if params.mobility == "nonlocal"
            else None
        )
        self.P2 = cheb.resample_to_gauss(n - 2)  # rate-form tension rows
        # tangential rows and inextensibility: the N-1 Lobatto points (ends included)
        self.Pt = cheb.interpolation_matrix(lobatto_nodes(n - 1))
        self.Pn = cheb.resample_to_gauss(n - 4)  # normal rows (4th order in x)
        self.PtD1 = self.Pt @ self.D1
        self.P_tn = np.vstack([self.Pt, self.Pn])
        # end operators: (2 ends, 2 ops, N) -> rows [end0 D2, end0 D3, end1 D2, end1 D3]
        self.end_ops = np.stack(
            [np.stack([self.D2[0], self.D3[0]]), np.stack([self.D2[-1], self.D3[-1]])]
        )
        self._gravity = {d: self.gravity_force(d) for d in (2, 3)}
        self._fp_off = np.zeros((n, n))
        self._fp_vec = np.zeros(n)
        for name in ("D1", "D2", "B", "c0", "Pt", "Pn", "PtD1", "end_ops"):
            setattr(self, name, np.ascontiguousarray(getattr(self, name), dtype=float))
        # T(0) = T(1) = 0: interior unknowns only
        self.D1_int = self.D1[:, 1:-1]
        # theory.py's quasi-steady rows: normal rows and end-condition rows of the scheme
        self.normal_rows = self.Pn
        self.end_rows = np.stack([self.D2[0], self.D3[0], self.D2[-1], self.D3[-1]])
        if scheme == "weak":
            self._build_weak()

    def _build_weak(self) -> None:
        """Galerkin operators of the weak scheme (module docstring)."""
        n, params = self.n, self.params
        # Gauss-Legendre, exact to degree 2 ng - 1 >= 3 n - 6 (the G integrand)
        ng = n + n // 2 + 4
        xg, wg = np.polynomial.legendre.leggauss(ng)
        sg, wg = 0.5 * (xg + 1.0), 0.5 * wg
        interp = self.cheb.interpolation_matrix(sg)  # (ng, N)
        e_g = params.beta * profiles.stiffness_profile(sg, params.profile, params.stiffness)
        d2g = interp @ self.D2
        stiff = d2g.T @ ((wg * e_g)[:, None] * d2g)  # S_ij = int beta_s l_i'' l_j''
        mass = interp.T @ (wg[:, None] * interp)
        self.mass_inv = np.linalg.inv(mass)
        self.B = np.ascontiguousarray(-self.mass_inv @ stiff)
        self._gauss_d1 = interp @ self.D1  # (ng, N): x_s at the Gauss points
        self._gauss_w = wg
        tcheb = Chebyshev(n - 1)  # tension: degree N - 2, values at its Lobatto points
        self._psi_w = tcheb.interpolation_matrix(sg) * wg[:, None]  # (ng, N-1)
        self._tension_to_nodes = tcheb.interpolation_matrix(self.s)  # (N, N-1)
        self.normal_rows = np.eye(n)
        self.end_rows = np.zeros((0, n))

    # ---------------------------------------------------------------------------------
    def gravity_force(self, d: int) -> np.ndarray:
        """(d N,) flattened weight force w e_g (zero if gravity is off)."""
        f = np.zeros((d, self.n))
        if self.params.gravity:
            f[1] = -self.w
        return f.reshape(-1)

    def mobility(self, x: np.ndarray, tangent=None, curvature=None) -> np.ndarray:
        """(d N, d N) mobility M(x) for positions x: (N, d)."""
        if tangent is None:
            tangent = self.D1 @ x
        m = local_mobility(tangent, self.c0)
        if self.finite_part is not None:
            if curvature is None:
                curvature = self.D2 @ x
            m += self.finite_part.matrix(x, tangent, curvature)
        return m

    def tension_force_matrix(self, tangent: np.ndarray) -> np.ndarray:
        """(d N, N-2) matrix F_T: interior tensions -> flattened (T x_s)_s."""
        n, d = tangent.shape
        # (D (T t_a))_i = sum_j D_ij t_ja T_j  for interior j
        ft = self.D1_int[None, :, :] * tangent[1:-1, :].T[:, None, :]  # (d, N, N-2)
        return ft.reshape(d * n, n - 2)

    def constraint_matrix(self, tangent: np.ndarray) -> np.ndarray:
        """(N-2, d N) matrix C: v -> P2 [ sum_a t_a (D v_a) ]."""
        n, d = tangent.shape
        c = np.einsum("ik,ka,kj->iaj", self.P2, tangent, self.D1)  # (N-2, d, N)
        return c.reshape(n - 2, d * n)

    def full_tension(self, t_unknowns: np.ndarray) -> np.ndarray:
        """(N,) node tension from the tension unknowns of the scheme (along axis 0).

        strong: the N - 2 interior values, zero end values re-attached; weak: the N - 1
        values of the degree-(N-2) polynomial, interpolated to the nodes.
        """
        if self.scheme == "weak":
            return self._tension_to_nodes @ t_unknowns
        out = np.zeros((self.n,) + np.shape(t_unknowns)[1:])
        out[1:-1] = t_unknowns
        return out

    def weak_constraint(self, x_star: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Weak scheme: G (N-1, d N) with G_q,(a j) = int psi_q x*_a' l_j' ds, and the
        right-hand side c_q = int psi_q (1 + |x*_s|^2) / 2 ds of G x = c."""
        tg = self._gauss_d1 @ x_star  # (ng, d)
        g = np.hstack(
            [(self._psi_w * tg[:, a, None]).T @ self._gauss_d1 for a in range(tg.shape[1])]
        )
        c = self._psi_w.T @ (0.5 * (1.0 + np.sum(tg * tg, axis=1)))
        return g, c

    def weak_tension_force(self, g: np.ndarray) -> np.ndarray:
        """Weak scheme: (d N, N-1) matrix T -> f_T = -Mass^-1 G^T T (per component)."""
        n = self.n
        d = g.shape[1] // n
        return -np.vstack([self.mass_inv @ g[:, a * n : (a + 1) * n].T for a in range(d)])

    # ---------------------------------------------------------------------------------
    def constrained_velocity(
        self, x: np.ndarray, force: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Velocity of shape x: (N, d) under a given force plus the tension that keeps it
        inextensible: force (d N,) or (d N, k) columns -> (x_t (d N[, k]), T (N[, k])).

        Solves x_t = M (force + F_T T) with the rate constraint (strong: P2 [x_s . D x_t]
        = 0 at N - 2 first-kind points; weak: G x_t = 0).
        """
        n, d = x.shape
        x = x - np.mean(x, axis=0)  # translation invariant (see _centred)
        tangent = self.D1 @ x
        mob = self.mobility(x, tangent)
        if self.scheme == "weak":
            con, _ = self.weak_constraint(x)
            ft = self.weak_tension_force(con)
        else:
            ft = self.tension_force_matrix(tangent)
            con = self.constraint_matrix(tangent)
        tension = np.linalg.solve(con @ (mob @ ft), -con @ (mob @ force))
        vel = mob @ (force + ft @ tension)
        return vel, self.full_tension(tension)

    def instantaneous(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Velocity and tension at shape x: (N, d) -> (x_t (N, d), T (N,))."""
        n, d = x.shape
        # the centred shape (see _centred: B's row sums are not exactly zero)
        x = x - np.mean(x, axis=0)
        f_other = (self.B @ x).T.reshape(-1) + self.gravity_force(d)
        vel, tension = self.constrained_velocity(x, f_other)
        return vel.reshape(d, n).T, tension

    def implicit(
        self, x_star: np.ndarray, a0: float, history: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Solve one linearly implicit step (compiled assembly; see ``implicit_reference``).

        x_star: (N, d) extrapolated geometry; a0: coefficient of x^{n+1};
        history: (N, d) the explicit part h of the time derivative.
        Returns x^{n+1}: (N, d) and T^{n+1}: (N,).
        """
        solve = self._implicit_weak if self.scheme == "weak" else self._implicit_compiled
        return _centred(solve, x_star, a0, history)

    def _implicit_compiled(
        self, x_star: np.ndarray, a0: float, history: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        n, d = x_star.shape
        fp = self.finite_part
        mat, rhs = kernels.assemble_step(
            np.ascontiguousarray(x_star, dtype=float),
            float(a0),
            np.ascontiguousarray(history, dtype=float),
            self.D1,
            self.D2,
            self.B,
            self.c0,
            self._gravity[d],
            fp is not None,
            self._fp_off if fp is None else fp.off_weight,
            self._fp_vec if fp is None else fp.sigma,
            self._fp_vec if fp is None else fp.w_diag,
            self.Pt,
            self.Pn,
            self.PtD1,
            self.end_ops,
        )
        _, _, z, info = dgesv(mat, rhs, overwrite_a=1, overwrite_b=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"singular step matrix (dgesv info = {info})")
        return z[: d * n].reshape(d, n).T, self.full_tension(z[d * n :])

    def implicit_reference(
        self, x_star: np.ndarray, a0: float, history: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Solve one linearly implicit step (see module docstring); plain numpy version.

        x_star: (N, d) extrapolated geometry; a0: coefficient of x^{n+1};
        history: (N, d) the explicit part h of the time derivative.
        Returns x^{n+1}: (N, d) and T^{n+1}: (N,).

        Rows of the (d N + N - 2)-square system, unknowns z = (x^{n+1} flattened, T interior):
        - tangential force balance at the N-1 Lobatto points: tau . P_t [a0 x - M f] = ...;
        - normal force balance (d - 1 directions) at the N-4 first-kind points;
        - normal parts of x_ss = x_sss = 0 at both ends, 4 (d - 1) rows (the tangential
          parts follow from inextensibility; imposing them too makes the system singular);
        - inextensibility x*_s . x^{n+1}_s = (1 + |x*_s|^2) / 2 at the N-1 Lobatto points.
        The weak scheme has a single (numpy) implementation, ``_implicit_weak``.
        """
        solve = self._implicit_weak if self.scheme == "weak" else self._implicit_numpy
        return _centred(solve, x_star, a0, history)

    def _implicit_numpy(
        self, x_star: np.ndarray, a0: float, history: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        n, d = x_star.shape
        nt, nn = n - 1, n - 4
        tangent = self.D1 @ x_star
        mob = self.mobility(x_star, tangent)  # (dN, dN)
        # node values projected to all collocation points, per component: (d, nt + nn, dN)
        pm = self.P_tn @ mob.reshape(d, n, d * n)
        tau_t = self.Pt @ tangent  # (N-1, d), unnormalised: also the linearisation point
        tau_hat = tau_t / np.sqrt(np.sum(tau_t * tau_t, axis=1))[:, None]
        nrm_n = _normal_frames(self.Pn @ tangent)  # (d-1, N-4, d)
        # row functionals psi_r = e_r . P_r M : (R, dN) with R = nt + (d-1) nn
        psi_t = np.einsum("ra,arJ->rJ", tau_hat, pm[:, :nt])
        psi_n = np.einsum("kra,arJ->krJ", nrm_n, pm[:, nt:]).reshape((d - 1) * nn, d * n)
        psi = np.concatenate([psi_t, psi_n], axis=0)
        phi = np.concatenate(
            [
                (tau_hat.T[:, :, None] * self.Pt[None]).transpose(1, 0, 2).reshape(nt, d * n),
                (nrm_n[..., None] * self.Pn[None, :, None, :]).reshape((d - 1) * nn, d * n),
            ],
            axis=0,
        )  # (R, dN): e_r . P_r (no mobility)
        ncols = d * n + n - 2
        nr = nt + (d - 1) * nn
        a = np.empty((ncols, ncols))
        b = np.empty(ncols)
        a[:nr, : d * n] = a0 * phi - (psi.reshape(nr, d, n) @ self.B).reshape(nr, d * n)
        a[:nr, d * n :] = -psi @ self.tension_force_matrix(tangent)
        b[:nr] = phi @ history.T.reshape(-1) + psi @ self.gravity_force(d)
        # free ends
        nrm_e = _normal_frames(tangent[[0, -1]])  # (d-1, 2, d)
        nb = 4 * (d - 1)
        ends = (nrm_e[:, :, None, :, None] * self.end_ops[None, :, :, None, :]).reshape(nb, d * n)
        a[nr : nr + nb, : d * n] = ends
        a[nr : nr + nb, d * n :] = 0.0
        b[nr : nr + nb] = 0.0
        r0 = nr + nb
        # inextensibility on the new positions
        a[r0:, : d * n] = (
            (tau_t.T[:, :, None] * self.PtD1[None]).transpose(1, 0, 2).reshape(nt, d * n)
        )
        a[r0:, d * n :] = 0.0
        b[r0:] = 0.5 * (1.0 + np.sum(tau_t * tau_t, axis=1))
        # equilibrate rows (the blocks differ by many orders of magnitude)
        scale = 1.0 / np.max(np.abs(a), axis=1)
        a *= scale[:, None]
        b *= scale
        _, _, z, info = dgesv(a, b, overwrite_a=1, overwrite_b=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"singular step matrix (dgesv info = {info})")
        x_new = z[: d * n].reshape(d, n).T
        return x_new, self.full_tension(z[d * n :])

    def _implicit_weak(
        self, x_star: np.ndarray, a0: float, history: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """One step of the weak scheme: unknowns z = (x^{n+1} flattened, T (N-1)),

            a0 x - M(x*) [ B x + F_T T ] = h + M(x*) w e_g      at the N nodes (d N rows),
            G(x*) x = c(x*)                                     (N - 1 weak rows),

        with B = -Mass^-1 S and F_T = -Mass^-1 G^T (module docstring).
        """
        # (called through _centred, which passes C-contiguous arrays: needed for bitwise resume)
        n, d = x_star.shape
        dn = d * n
        mob = self.mobility(x_star)
        g, c = self.weak_constraint(x_star)
        ft = self.weak_tension_force(g)
        ncols = dn + n - 1
        a = np.empty((ncols, ncols))
        b = np.empty(ncols)
        mb = (mob.reshape(dn, d, n) @ self.B).reshape(dn, dn)  # M (I_d (x) B)
        a[:dn, :dn] = -mb
        a[np.arange(dn), np.arange(dn)] += a0
        a[:dn, dn:] = -mob @ ft
        b[:dn] = history.T.reshape(-1) + mob @ self._gravity[d]
        a[dn:, :dn] = g
        a[dn:, dn:] = 0.0
        b[dn:] = c
        scale = 1.0 / np.max(np.abs(a), axis=1)
        a *= scale[:, None]
        b *= scale
        _, _, z, info = dgesv(a, b, overwrite_a=1, overwrite_b=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"singular step matrix (dgesv info = {info})")
        return z[:dn].reshape(d, n).T, self.full_tension(z[dn:])

    def step_strain(self, x_new: np.ndarray, x_star: np.ndarray) -> float:
        """How well the extrapolated geometry x* of a step matched its result x^{n+1}.

        strong: max | |x_s|^2 - 1 | at the N-1 constraint points, which equals
        max |x^{n+1}_s - x*_s|^2 there (module docstring); weak: max |x^{n+1}_s - x*_s|^2 at
        the same points directly (its |x_s|^2 - 1 also holds the spatial residual of the
        weak constraint, which no time step can reduce).
        """
        if self.scheme == "weak":
            dxs = self.PtD1 @ (x_new - x_star)
            return float(np.max(np.sum(dxs * dxs, axis=1)))
        return self.collocation_strain(x_new)

    def collocation_strain(self, x: np.ndarray) -> float:
        """max | |x_s|^2 - 1 | at the N-1 inextensibility points (|x_s - x*_s|^2 after a step)."""
        # (not centred, unlike length_error: an error ~ N^2 ulp |x| is far below the 1e-4 a
        # step is judged by, and this runs every step)
        xs = self.PtD1 @ x
        return float(np.abs(np.einsum("ij,ij->i", xs, xs) - 1.0).max())

    def min_mobility_eigenvalue(self, x: np.ndarray) -> float:
        """Smallest eigenvalue of the symmetric part of the L2-weighted mobility at shape x.

        The continuous operator is symmetric positive in L2; its discrete version
        A = W^{1/2} M W^{-1/2} (W = Clenshaw-Curtis weights) should have a positive symmetric
        part. A non-positive value means slender-body theory is not resolved for (eps, N).
        """
        n, d = x.shape
        mob = self.mobility(x)
        sw = np.sqrt(np.tile(self.cheb.weights, d))
        a = sw[:, None] * mob / sw[None, :]
        return float(np.linalg.eigvalsh(0.5 * (a + a.T)).min())

    def length_error(self, x: np.ndarray) -> float:
        """max_i | |x_s(s_i)| - 1 | (of the centred shape: D1's row sums are ~ N^2 ulp)."""
        tangent = self.D1 @ (x - x.sum(axis=0) * (1.0 / len(x)))
        return float(np.abs(np.sqrt(np.einsum("ia,ia->i", tangent, tangent)) - 1.0).max())


def _centred(solve, x_star: np.ndarray, a0: float, history: np.ndarray):
    """Run a step solver in a frame centred on the mean of x* (exact translation invariance).

    The step is a0 x - M(x*)[B x + F_T T] = h + M(x*) w e_g with B annihilating constants
    and M depending on differences and tangents only, so x = c + y with a constant c gives
    the same system for y with h - a0 c. In floating point B does not annihilate constants:
    its row sums are ~ ulp x |B| (|beta D4| ~ beta N^8, so 1e-2 beta at n = 64), and a
    filament that has fallen a distance Y would feel a spurious force ~ Y beta N^8 ulp
    (found by an independent study: at beta = 0.1, Y = 60, n = 64 it rotated the rod at
    0.28 / t*). In the centred frame the only trace of Y is the round-off of the final sum.
    """
    # C-contiguous copies first: numpy's summation order (so the rounding of the mean) and
    # BLAS kernels depend on the memory layout, and a resumed run (states read back from a
    # file) must repeat an uninterrupted one bit for bit
    x_star = np.ascontiguousarray(x_star, dtype=float)
    history = np.ascontiguousarray(history, dtype=float)
    c = x_star.sum(axis=0) * (1.0 / x_star.shape[0])  # the mean (np.mean costs 2 us more)
    y, tension = solve(x_star - c, a0, history - a0 * c)
    return y + c, tension


def _normal_frames(tangent: np.ndarray) -> np.ndarray:
    """(d-1, M, d) orthonormal bases of the planes normal to the M vectors tangent: (M, d)."""
    m, d = tangent.shape
    t = tangent / np.linalg.norm(tangent, axis=1)[:, None]
    if d == 2:
        return np.stack([-t[:, 1], t[:, 0]], axis=1)[None]
    # first normal: the coordinate axis least aligned with t, made orthogonal to t
    axis = np.zeros((m, 3))
    axis[np.arange(m), np.argmin(np.abs(t), axis=1)] = 1.0
    n1 = axis - np.einsum("ma,ma->m", axis, t)[:, None] * t
    n1 /= np.linalg.norm(n1, axis=1)[:, None]
    n2 = np.cross(t, n1)
    return np.stack([n1, n2])
