"""Fragments of an eroded body and their disk-equivalent sizes (paper §4, Campbell et al. 2007).

Every intact material point is a sphere of its own volume, radius (3V/4pi)^(1/3); two points are
connected when their spheres overlap (distance < sum of radii); a fragment is a connected
component. Its size is the radius of the disk with its volume V and thickness t,
r = sqrt(V / (pi t)). The thickness is that of the uniform slab with the same second moment
across the fragment's mid-surface (a quadratic surface fitted to plate-like fragments, so that
curvature does not count as thickness): t = sqrt(12 s^2 + h^2), s^2 the volume-weighted variance
of the point centres' distances to the mid-surface, h^2 the volume-weighted mean of V_p^(2/3)
(each point stands for a cube of its volume). See docs/fragments.md.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

#: A fragment's mid-surface is fitted as a quadratic (curvature removed) when its in-plane second
#: moment exceeds this multiple of its through-thickness one and it has at least this many points.
PLATE_ASPECT = 4.0
MIN_POINTS_CURVED = 10

#: minimum fragment sizes (points) over which runs report the disk-radius statistics
REPORTED_MIN_POINTS = (2, 10, 100)


#: candidate pairs tested at once by ``overlap_components`` (their temporaries: ~100 B a pair)
PAIR_CHUNK = 2**20


def radius_statistics(n_points, volume, disk_radius, min_points: int = 2) -> dict[str, float]:
    """Disk-radius statistics [m] over the fragments of at least ``min_points`` points (default
    2: every multi-point fragment): count, mean, standard deviation, and the volume-weighted mean
    (the radius of the fragment an average unit of mass is in)."""
    if not (isinstance(min_points, (int, np.integer)) and min_points >= 1):
        raise ValueError(f"min_points = {min_points!r} must be an integer >= 1")
    keep = np.asarray(n_points) >= min_points
    r, v = np.asarray(disk_radius)[keep], np.asarray(volume)[keep]
    if not len(r):
        return {"fragments": 0, "disk_radius_mean": math.nan, "disk_radius_std": math.nan,
                "disk_radius_volume_weighted_mean": math.nan}
    return {"fragments": int(len(r)), "disk_radius_mean": float(r.mean()),
            "disk_radius_std": float(r.std()),
            "disk_radius_volume_weighted_mean": float(np.average(r, weights=v))}


@dataclass
class Fragments:
    """Fragments sorted by volume, largest first.

    labels (M,): fragment index of every material point, -1 for failed points. Per fragment (F,):
    n_points, volume [m^3], thickness [m], disk_radius [m] (sqrt(volume / (pi thickness))),
    centroid (F, 3) [m] (volume-weighted), normal (F, 3) (unit thickness direction: smallest
    principal axis of the fragment's second moment, sign arbitrary). Single-point fragments are kept in the arrays, flagged by ``single``, and left
    out of ``statistics()``.
    """

    labels: np.ndarray
    n_points: np.ndarray
    volume: np.ndarray
    thickness: np.ndarray
    disk_radius: np.ndarray
    centroid: np.ndarray
    normal: np.ndarray

    def __len__(self) -> int:
        return len(self.volume)

    @property
    def single(self) -> np.ndarray:
        """(F,) bool: fragments made of one material point."""
        return self.n_points == 1

    @property
    def n_single(self) -> int:
        return int(self.single.sum())

    def statistics(self, min_points: int = 2) -> dict[str, float]:
        """:func:`radius_statistics` of these fragments."""
        stats = radius_statistics(self.n_points, self.volume, self.disk_radius, min_points)
        return {**stats, "single_point_fragments": self.n_single}

    def table(self, path: str | Path | None = None) -> str:
        """CSV table, one row a fragment (SI units); also written to ``path`` when given."""
        out = io.StringIO()
        out.write("fragment,n_points,volume_m3,thickness_m,disk_radius_m,"
                  "centroid_x_m,centroid_y_m,centroid_z_m\n")
        for f in range(len(self)):
            c = self.centroid[f]
            out.write(f"{f},{self.n_points[f]},{self.volume[f]:.9e},{self.thickness[f]:.9e},"
                      f"{self.disk_radius[f]:.9e},{c[0]:.9e},{c[1]:.9e},{c[2]:.9e}\n")
        text = out.getvalue()
        if path is not None:
            Path(path).write_text(text)
        return text


def find_fragments(positions, volumes, failed, components=None, ranks=None) -> Fragments:
    """Fragments of the intact material points (paper §4).

    positions (M, 3) current positions [m]; volumes (M,) current volumes [m^3], > 0 for intact
    points; failed (M,) bool, eroded points (they belong to no fragment and connect nothing).
    components: optional (M,) integers, equal for the intact points of one fragment (the labels
    that :func:`pyotm.distributed_fragments.fragment_components` finds across ranks); without
    it the connected components of the overlap graph (:func:`overlap_components`).

    ranks: in a distributed run (:class:`pyotm.distributed.Ranks`, every rank calls it), the
    points given are this rank's own and ``components`` their labels across the ranks: every
    fragment's sums over its points are then added over the ranks (``sum_to_all``), so that
    every rank holds the whole table and the ``labels`` of its own points. A fragment whose
    points one rank holds gets bitwise one process's values (its sums add zeros from the
    others); one that crosses ranks agrees to round-off (its partial sums add in another order).
    """
    x_all = np.asarray(positions, dtype=np.float64)
    m = len(x_all)
    if x_all.shape != (m, 3):
        raise ValueError(f"positions must have shape (M, 3), got {x_all.shape}")
    v_all = np.asarray(volumes, dtype=np.float64)
    failed = np.asarray(failed)
    if v_all.shape != (m,) or failed.shape != (m,) or failed.dtype != np.bool_:
        raise ValueError(f"volumes (float) and failed (bool) must have shape ({m},), got "
                         f"{v_all.shape} and {failed.shape} {failed.dtype}")
    if ranks is not None and components is None:
        raise ValueError("find_fragments: the points of a rank (ranks given) need their "
                         "components across the ranks")
    intact = np.flatnonzero(~failed)
    x, vol = x_all[intact], v_all[intact]
    if not np.all(np.isfinite(x)) or not np.all(vol > 0.0):
        raise ValueError("intact points need finite positions and volumes > 0")
    labels = np.full(m, -1, dtype=np.intp)
    if components is None:
        n_frag, comp = overlap_components(x, vol)
    else:
        components = np.asarray(components)
        if components.shape != (m,):
            raise ValueError(f"components must have shape ({m},), got {components.shape}")
        kinds = np.unique(components[intact])
        if ranks is not None:  # every rank's fragments, in the order of their labels
            kinds = np.unique(np.concatenate(ranks.allgather(kinds)))
        n_frag = len(kinds)
        comp = np.searchsorted(kinds, components[intact]).astype(np.intp)
    sums = _Sums(comp, n_frag, ranks)
    counted = sums.of(np.column_stack([np.ones(len(comp)), vol]))
    n_points, volume = np.rint(counted[:, 0]).astype(np.intp), counted[:, 1].copy()
    centroid, normal, thickness = _thickness(x, vol, comp, n_points, volume, sums)
    disk_radius = np.sqrt(volume / (np.pi * thickness))
    order = np.lexsort((centroid[:, 2], centroid[:, 1], centroid[:, 0], -n_points, -volume))
    rank = np.empty(n_frag, dtype=np.intp)
    rank[order] = np.arange(n_frag)
    labels[intact] = rank[comp]
    return Fragments(labels=labels, n_points=n_points[order], volume=volume[order],
                     thickness=thickness[order], disk_radius=disk_radius[order],
                     centroid=centroid[order], normal=normal[order])


class _Sums:
    """Per-fragment sums of per-point values: ``np.bincount`` over the points' fragments
    ``comp`` (P,), then, with ``ranks``, added over the ranks (one ``sum_to_all`` a call,
    whatever the number of columns)."""

    def __init__(self, comp: np.ndarray, n_frag: int, ranks=None):
        self.comp, self.n_frag, self.ranks = comp, n_frag, ranks

    def of(self, values: np.ndarray, points: np.ndarray | None = None) -> np.ndarray:
        """(F,) or (F, k): the sums of ``values`` (P,) or (P, k) over each fragment's points
        (only those of ``points``, an index into them, where given)."""
        comp = self.comp if points is None else self.comp[points]
        columns = values[:, None] if values.ndim == 1 else values
        out = np.empty((self.n_frag, columns.shape[1]))
        for k in range(columns.shape[1]):
            out[:, k] = np.bincount(comp, weights=columns[:, k], minlength=self.n_frag)
        if self.ranks is not None:
            self.ranks.sum_to_all(out)
        return out[:, 0] if values.ndim == 1 else out


def overlap_components(x: np.ndarray, vol: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected components of the overlap graph of the spheres of volume ``vol`` at ``x``
    (N, 3): their number and the component of each sphere (scipy's numbering)."""
    n = len(x)
    if n == 0:
        return 0, np.zeros(0, dtype=np.intp)
    radius = np.cbrt(3.0 * vol / (4.0 * np.pi))
    pairs = cKDTree(x).query_pairs(2.0 * radius.max(), output_type="ndarray")
    keep = np.empty(len(pairs), dtype=bool)
    for start in range(0, len(pairs), PAIR_CHUNK):  # bounded temporaries (paper: ~1e7 pairs)
        i, j = pairs[start:start + PAIR_CHUNK, 0], pairs[start:start + PAIR_CHUNK, 1]
        d = x[i] - x[j]
        keep[start:start + PAIR_CHUNK] = np.einsum("ij,ij->i", d, d) < (radius[i] + radius[j]) ** 2
    pairs = pairs[keep]
    graph = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])),
                       shape=(n, n))
    n_frag, comp = connected_components(graph, directed=False)
    return n_frag, comp.astype(np.intp)


def _weighted_mean(sums, weight, values, volume, points=None):
    """Per-fragment volume-weighted mean of ``values`` (P,) or (P, k) (of the points
    ``points`` only, where given)."""
    products = weight * values if values.ndim == 1 else weight[:, None] * values
    totals = sums.of(products, points)
    return totals / volume if values.ndim == 1 else totals / volume[:, None]


def _second_moments(sums, weight, a, volume, points=None):
    """Per-fragment volume-weighted means of a_i a_j, (F, k, k), for a (P, k)."""
    k = a.shape[1]
    pairs = [(i, j) for i in range(k) for j in range(i, k)]
    means = _weighted_mean(sums, weight, np.stack([a[:, i] * a[:, j] for i, j in pairs], axis=1),
                           volume, points)
    out = np.empty((len(volume), k, k))
    for column, (i, j) in enumerate(pairs):
        out[:, i, j] = out[:, j, i] = means[:, column]
    return out


def _thickness(x, vol, comp, n_points, volume, sums):
    """Centroid, thickness direction and slab-equivalent thickness of every fragment."""
    centroid = _weighted_mean(sums, vol, x, volume)
    d = x - centroid[comp]
    cov = _second_moments(sums, vol, d, volume)
    lam, axes = np.linalg.eigh(cov)                       # ascending: axes[..., 0] is the normal
    normal = axes[:, :, 0]
    w = np.einsum("pi,pi->p", d, normal[comp])             # distance to the tangent plane
    residual = w
    lam = np.maximum(lam, 0.0)                             # round-off of a flat or line cloud
    plate = ((n_points >= MIN_POINTS_CURVED) & (lam[:, 1] > PLATE_ASPECT * lam[:, 0])
             & (lam[:, 1] > 1e-12 * lam[:, 2]))
    if plate.any():  # the same on every rank: n_points and lam are the fragments' own
        residual = _remove_curvature(d, w, vol, comp, axes, lam, plate, volume, sums)
    moments = _weighted_mean(sums, vol, np.column_stack([residual, residual**2,
                                                         np.cbrt(vol) ** 2]), volume)
    mean, mean2, h2 = moments[:, 0], moments[:, 1], moments[:, 2]
    s2 = np.maximum(mean2 - mean**2, 0.0)
    return centroid, normal, np.sqrt(12.0 * s2 + h2)


def _remove_curvature(d, w, vol, comp, axes, lam, plate, volume, sums):
    """Distances to a least-squares quadratic mid-surface w = f(u, v) of every plate fragment.

    (u, v) are the in-plane principal coordinates, scaled by their standard deviations so that
    the normal equations are well conditioned; the distance is measured along the surface normal.
    Points of other fragments keep their distance ``w`` to the tangent plane.
    """
    pts = np.flatnonzero(plate[comp])
    residual = w.copy()
    d, w, vol, comp = d[pts], w[pts], vol[pts], comp[pts]
    su, sv = np.sqrt(lam[:, 2])[comp], np.sqrt(lam[:, 1])[comp]
    u = np.einsum("pi,pi->p", d, axes[:, :, 2][comp]) / su
    v = np.einsum("pi,pi->p", d, axes[:, :, 1][comp]) / sv
    basis = np.stack([np.ones_like(u), u, v, u * u, u * v, v * v], axis=1)
    normal_matrix = _second_moments(sums, vol, basis, volume, pts)
    rhs = _weighted_mean(sums, vol, basis * w[:, None], volume, pts)
    ev = np.linalg.eigvalsh(normal_matrix[plate])
    fit = np.flatnonzero(plate)[ev[:, 0] > 1e-10 * ev[:, -1]]
    coef = np.zeros((len(volume), 6))
    coef[fit] = np.linalg.solve(normal_matrix[fit], rhs[fit][:, :, None])[:, :, 0]
    c = coef[comp]
    slope_u = (c[:, 1] + 2.0 * c[:, 3] * u + c[:, 4] * v) / su
    slope_v = (c[:, 2] + c[:, 4] * u + 2.0 * c[:, 5] * v) / sv
    residual[pts] = (w - np.einsum("pk,pk->p", c, basis)) / np.sqrt(1.0 + slope_u**2 + slope_v**2)
    return residual
