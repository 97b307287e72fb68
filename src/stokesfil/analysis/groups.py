"""Diagnostics of runs of many fibres: the group's motion, pairs, clouds, clusters.

Every function takes a run of M fibres (a ``Result``: t (nt,), s (N,), x (nt, M, N, 3)) and is
pure. Positions of a fibre are summarised by its centre (the mean of its centreline, the
centre of mass for uniform weight: int_0^1 x ds with the solver's quadrature). Conventions as
in ``analysis/diagnostics.py``: gravity along -y, time in t*, lengths in L.

- ``centres``: (nt, M, 3) the fibres' centres; ``group_velocity``: (nt, 3) the velocity of
  the mean of the centres (the group's centre of mass);
- ``pair_separation`` / ``relative_orientation``: distance between the centres of fibres i, j
  and the angle between their end-to-end vectors, against time;
- ``cloud_size`` (radius of gyration of the centres) and ``cloud_aspect`` (vertical over
  horizontal extent of the centres: the rms of the y coordinates over the rms horizontal
  distance from the cloud's axis);
- ``clusters``: the number of groups of fibres connected by node-to-node distances below a
  threshold, against time.
"""

from __future__ import annotations

import numpy as np

from stokesfil.analysis.diagnostics import quadrature_weights, time_derivative

__all__ = [
    "centres",
    "cloud_aspect",
    "cloud_size",
    "clusters",
    "group_summary",
    "group_velocity",
    "pair_separation",
    "relative_orientation",
]


def _x(run) -> np.ndarray:
    x = np.asarray(run.x, dtype=float)
    if x.ndim != 4:
        raise ValueError(f"a run of many fibres has x of shape (nt, M, N, 3), got {x.shape}")
    return x


def centres(run) -> np.ndarray:
    """(nt, M, 3) centre of each fibre: int_0^1 x ds."""
    q = quadrature_weights(run.s)
    return np.einsum("j,tmjk->tmk", q / q.sum(), _x(run))


def group_velocity(run) -> np.ndarray:
    """(nt, 3) velocity of the mean of the fibres' centres (second-order differences)."""
    return time_derivative(run.t, centres(run).mean(axis=1))


def pair_separation(run, i: int, j: int) -> np.ndarray:
    """(nt,) distance between the centres of fibres i and j."""
    c = centres(run)
    return np.linalg.norm(c[:, i] - c[:, j], axis=1)


def relative_orientation(run, i: int, j: int) -> np.ndarray:
    """(nt,) angle in [0, pi] between the end-to-end vectors x(1) - x(0) of fibres i and j."""
    x = _x(run)
    s = np.asarray(run.s)
    head, tail = int(np.argmax(s)), int(np.argmin(s))
    a = x[:, i, head] - x[:, i, tail]
    b = x[:, j, head] - x[:, j, tail]
    cos = np.einsum("tk,tk->t", a, b) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return np.arccos(np.clip(cos, -1.0, 1.0))


def cloud_size(run) -> np.ndarray:
    """(nt,) radius of gyration of the fibres' centres about their mean."""
    c = centres(run)
    return np.sqrt(np.mean(np.sum((c - c.mean(axis=1, keepdims=True)) ** 2, axis=2), axis=1))


def cloud_aspect(run) -> np.ndarray:
    """(nt,) vertical over horizontal extent of the centres: rms(y - <y>) over the rms
    horizontal distance from the vertical axis through the mean (1 for an isotropic ball)."""
    c = centres(run)
    d = c - c.mean(axis=1, keepdims=True)
    vertical = np.sqrt(np.mean(d[..., 1] ** 2, axis=1))
    # per horizontal direction, so that an isotropic ball gives 1
    horizontal = np.sqrt(np.mean(d[..., 0] ** 2 + d[..., 2] ** 2, axis=1) / 2.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return vertical / horizontal


def clusters(run, distance: float) -> np.ndarray:
    """(nt,) number of clusters: fibres i, j belong together when some nodes of the two are
    closer than ``distance`` (L), and clusters are the connected components of that graph."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    x = _x(run)
    nt, m, n, _ = x.shape
    owner = np.repeat(np.arange(m), n)
    out = np.empty(nt, dtype=int)
    for k in range(nt):
        pairs = cKDTree(x[k].reshape(m * n, 3)).query_pairs(distance, output_type="ndarray")
        i, j = owner[pairs[:, 0]], owner[pairs[:, 1]]
        keep = i != j
        graph = coo_matrix((np.ones(keep.sum()), (i[keep], j[keep])), shape=(m, m))
        out[k] = connected_components(graph, directed=False)[0]
    return out


def group_summary(run, *, cluster_distance: float = 0.1) -> dict:
    """Numbers of a many-fibre run at its last frame: M, the group velocity, cloud size and
    aspect, the number of clusters (``cluster_distance``), and for a pair their separation
    and relative orientation."""
    x = _x(run)
    m = x.shape[1]
    velocity = group_velocity(run)[-1].tolist() if len(run.t) >= 3 else [float("nan")] * 3
    out = {
        "fibres": m,
        "t_end": float(run.t[-1]) if len(run.t) else float("nan"),
        "group_velocity": velocity,
        "group_speed": float(np.linalg.norm(velocity)),
        "cloud_size": float(cloud_size(run)[-1]),
        "cloud_aspect": float(cloud_aspect(run)[-1]),
        "clusters": int(clusters(run, cluster_distance)[-1]),
    }
    if m == 2:
        out["pair_separation"] = float(pair_separation(run, 0, 1)[-1])
        out["relative_orientation"] = float(relative_orientation(run, 0, 1)[-1])
    return out
