"""Geometry of the Campbell et al. (2007) spherical cap (paper §3, Fig. 3b; VALIDATION.md §1).

A spherical shell segment of radius of curvature R = 200 mm, in-plane radius R_l = 92 mm and
thickness 3 mm; the lip and the supports are omitted. The symmetry axis is z, the convex (outer,
front) surface faces +z and the explosive lies on the concave back side. The sphere that carries
R (the *reference surface*: mid, inner or outer, a parameter) has its centre at (0, 0, -R), so the
reference surface passes through the origin at the pole. The lateral edge is the cone through the
centre whose trace on the reference surface has in-plane radius R_l (the edge is normal to the
shell). Lengths in metres.

Mesh (see docs/spherical_cap.md): a hexagonal lattice of spacing h on the disk of radius S = R α
(the arc length from the pole to the edge, sin α = R_l / R), a ring of boundary points at S, a few
spring-relaxation sweeps of the points near the ring (Persson & Strang 2004) and a Delaunay
triangulation; the disk is mapped onto the reference surface by arc length (polar angle ρ / R,
an azimuthal equidistant map, so the lattice keeps its spacing along meridians and shrinks by at
most sin α / α ≈ 3.6 % along parallels), extruded radially through the thickness in ``layers``
prism layers, and each prism is split into 3 tetrahedra by the vertex-id rule (every quadrilateral
face is cut by the diagonal through its lowest-id vertex), which makes the mesh conforming.
Each prism layer holds 3 levels of material points (barycentres at 1/4, 1/2, 3/4 of its height).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay, cKDTree

from ...discretisation import Discretisation, from_tetrahedra, tet_volumes
from ...drive import FacetPressure, friedlander
from ...exposed_surface import ExposedSurfacePressure
from ...imperfection import ThicknessImperfection
from ...symmetry import SymmetryPlane

#: Named resolutions: in-plane lattice spacing [m] and prism layers through the thickness.
#: Counts (nodes, material points) are listed in docs/spherical_cap.md. Every preset keeps the
#: in-plane spacing below 2.2 x the layer height, so that the spheres of the material points'
#: own volumes overlap in-plane and an intact cap is one fragment (paper §4; see the test).
PRESETS = {
    "tiny": {"spacing": 7.0e-3, "layers": 1},
    "default": {"spacing": 3.0e-3, "layers": 2},
    "fine": {"spacing": 1.5e-3, "layers": 3},
    "paper": {"spacing": 0.94e-3, "layers": 4},
}

#: 304L density of Table 1 [kg/m^3].
DENSITY = 8000.0


def disk_triangulation(radius: float, spacing: float, relaxation_sweeps: int = 10):
    """Well-shaped triangulation of the disk of ``radius`` with edge length ``spacing`` [m].

    Hexagonal lattice (one point at the centre) clipped to ``radius - spacing / 2``, plus
    ``ceil(2 pi radius / spacing)`` equally spaced points on the circle; the interior points are
    relaxed by ``relaxation_sweeps`` sweeps of repulsive springs (rest length 1.2x the mean edge,
    Persson & Strang 2004), which leave the perfect lattice in equilibrium and only move the points
    near the ring. Returns ``(points (n, 2), triangles (T, 3), on_circle (n,) bool)``.
    """
    _check_disk(radius, spacing)
    lattice = _hexagonal_lattice(radius, spacing)
    n_ring = int(np.ceil(2 * np.pi * radius / spacing))
    phi = 2 * np.pi * np.arange(n_ring) / n_ring
    points = np.vstack([lattice, radius * np.stack([np.cos(phi), np.sin(phi)], axis=1)])
    n_free = len(lattice)
    _relax(points, n_free, radius, spacing, relaxation_sweeps)
    triangles = _raster_order(points, Delaunay(points).simplices.astype(np.intc), spacing)
    on_circle = np.arange(len(points)) >= n_free
    return points, triangles, on_circle


def _raster_order(points: np.ndarray, triangles: np.ndarray, spacing: float) -> np.ndarray:
    """``triangles`` in rows of ``spacing`` by their centroids, each row by x: Qhull lists its
    simplices in no spatial order, and the material points of a layer follow the triangles,
    so that consecutive points would gather and scatter their nodes from all over the disk,
    through the caches (``benchmarks/bench_restored_kernels.py --order``). The mesh is the same
    set of triangles."""
    centroid = points[triangles].mean(axis=1)
    row = np.floor((centroid[:, 1] - centroid[:, 1].min()) / spacing)
    return np.ascontiguousarray(triangles[np.lexsort((centroid[:, 0], row))])


def _check_disk(radius: float, spacing: float) -> None:
    if not radius > 0:
        raise ValueError(f"radius must be positive, got {radius}")
    if not 0 < spacing <= radius / 3:
        raise ValueError(f"spacing must be in (0, radius / 3] = (0, {radius / 3}], got {spacing}")


def _hexagonal_lattice(radius: float, spacing: float) -> np.ndarray:
    """The points (n, 2) of the hexagonal lattice of edge ``spacing`` with a point at the centre,
    closer than ``radius - spacing / 2`` to it."""
    m_j = int(np.ceil(radius / (spacing * np.sqrt(3) / 2))) + 1
    m_i = int(np.ceil(radius / spacing)) + m_j
    i, j = (a.ravel() for a in np.meshgrid(np.arange(-m_i, m_i + 1), np.arange(-m_j, m_j + 1)))
    lattice = spacing * np.stack([i + 0.5 * j, np.sqrt(3) / 2 * j], axis=1)
    return lattice[np.hypot(*lattice.T) < radius - 0.5 * spacing]


def _relax(points: np.ndarray, n_free: int, radius: float, spacing: float, sweeps: int,
           slides=(), fixed=None) -> None:
    """``sweeps`` sweeps of repulsive springs (rest length 1.2x the RMS edge) on the first
    ``n_free`` points, in place, kept within ``radius - 0.3 spacing`` of the centre. ``slides``:
    pairs (mask, unit direction) of points that move only along their line through the centre
    (and stay on its positive side); ``fixed``: a mask of points that do not move."""
    for _ in range(sweeps):
        edges = _edges(Delaunay(points).simplices)
        d = points[edges[:, 1]] - points[edges[:, 0]]
        length = np.linalg.norm(d, axis=1)
        rest = 1.2 * np.sqrt(np.mean(length**2))
        push = (np.maximum(rest - length, 0.0) / length)[:, None] * d
        force = np.stack([np.bincount(edges[:, 1], push[:, c], len(points))
                          - np.bincount(edges[:, 0], push[:, c], len(points)) for c in range(2)], 1)
        for mask, direction in slides:
            force[mask] = (force[mask] @ direction)[:, None] * direction
        if fixed is not None:
            force[fixed] = 0.0
        points[:n_free] += 0.2 * force[:n_free]
        rho = np.hypot(*points[:n_free].T)
        limit = radius - 0.3 * spacing
        points[:n_free] *= np.minimum(1.0, limit / np.maximum(rho, 1e-300))[:, None]
        for mask, direction in slides:
            points[mask] = np.maximum(points[mask] @ direction, 0.0)[:, None] * direction


#: sectors a cap model may be (degrees): their two cut edges run along rows of the hexagonal
#: lattice (0 and a multiple of 60 degrees), and the sector is convex (below 180)
SECTORS_DEG = (60.0, 120.0, 360.0)


def sector_triangulation(radius: float, spacing: float, sector_deg: float,
                         relaxation_sweeps: int = 10):
    """Triangulation of the circular sector 0 <= phi <= ``sector_deg`` (one of
    :data:`SECTORS_DEG` below 360) of the disk of ``radius``, edge length ``spacing`` [m]: the
    lattice of :func:`disk_triangulation` in the sector (its cut edges are lattice rows, so
    they hold lattice points at the lattice spacing), the circle's points at the same arc
    length, and the same relaxation, in which the points on a cut edge slide along it and the
    centre stays. Returns ``(points (n, 2), triangles (T, 3), on_circle (n,) bool,
    on_edge (n, 2) bool)``: ``on_edge[:, 0]`` on phi = 0, ``on_edge[:, 1]`` on phi = sector."""
    if sector_deg not in SECTORS_DEG[:-1]:
        raise ValueError(f"sector_deg must be one of {SECTORS_DEG[:-1]} for a sector, "
                         f"got {sector_deg}")
    _check_disk(radius, spacing)
    angle = np.radians(sector_deg)
    lattice = _hexagonal_lattice(radius, spacing)
    edge_directions = np.array([[1.0, 0.0], [np.cos(angle), np.sin(angle)]])
    normals = np.array([[0.0, 1.0], [np.sin(angle), -np.cos(angle)]])  # into the sector
    tol = 1e-9 * spacing
    lattice = lattice[np.all(lattice @ normals.T >= -tol, axis=1)]
    n_ring = int(np.ceil(angle * radius / spacing))
    phi = angle * np.arange(n_ring + 1) / n_ring
    points = np.vstack([lattice, radius * np.stack([np.cos(phi), np.sin(phi)], axis=1)])
    n_free = len(lattice)
    on_edge = np.abs(points @ normals.T) <= tol
    _relax(points, n_free, radius, spacing, relaxation_sweeps,
           slides=[(on_edge[:, e], edge_directions[e]) for e in range(2)],
           fixed=np.hypot(*points.T) <= tol)
    triangles = _raster_order(points, Delaunay(points).simplices.astype(np.intc), spacing)
    on_circle = np.arange(len(points)) >= n_free
    return points, triangles, on_circle, on_edge


def _edges(triangles: np.ndarray) -> np.ndarray:
    """Unique edges (E, 2) of a triangulation, lower id first."""
    e = np.sort(np.vstack([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]),
                axis=1).astype(np.int64)
    n = int(e.max()) + 1
    key = np.unique(e[:, 0] * n + e[:, 1])
    return np.stack([key // n, key % n], axis=1)


def prism_tetrahedra(n_surface: int, triangles: np.ndarray, layers: int) -> np.ndarray:
    """Split the prisms ``triangles x [k, k+1]`` (k < ``layers``) into 3 tetrahedra each.

    Vertex ``i`` of surface layer ``k`` has id ``k * n_surface + i``. With the triangle's ids
    sorted (v0 < v1 < v2) the lowest id of a lateral face (vi, vj, vi', vj'), i < j, is vi, so the
    face is cut by vi-vj' in both prisms that share it: the mesh is conforming. The tetrahedra are
    (v0 v1 v2 v2'), (v0 v1 v1' v2'), (v0 v0' v1' v2'). Returns ``(3 T layers, 4)`` ids.
    """
    v = np.sort(np.asarray(triangles), axis=1)
    k = np.arange(layers)[:, None, None] * n_surface
    b0, b1, b2 = (v[None, :, c] + k[..., 0] for c in range(3))
    t0, t1, t2 = b0 + n_surface, b1 + n_surface, b2 + n_surface
    tets = np.stack([np.stack([b0, b1, b2, t2], -1), np.stack([b0, b1, t1, t2], -1),
                     np.stack([b0, t0, t1, t2], -1)], axis=2)
    return np.ascontiguousarray(tets.reshape(-1, 4), dtype=np.intc)


def tet_quality(vertices: np.ndarray, tets: np.ndarray) -> dict:
    """Shape measures of a tetrahedral mesh.

    ``min_dihedral_deg`` / ``max_dihedral_deg``: extreme dihedral angles (70.5 deg for a regular
    tetrahedron; a sliver has angles near 0 and 180); ``max_aspect_ratio``: the largest
    longest-edge / (2 sqrt(6) inradius), 1 for a regular tetrahedron.
    """
    p = vertices[tets]  # (M, 4, 3)
    faces = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
    a, b, c = (p[:, faces[:, i]] for i in range(3))  # (M, 4, 3)
    area_vec = 0.5 * np.cross(b - a, c - a)
    area = np.linalg.norm(area_vec, axis=-1)
    normal = area_vec / area[..., None]
    pairs = np.array([(i, j) for i in range(4) for j in range(i + 1, 4)])
    cos_n = np.einsum("mpk,mpk->mp", normal[:, pairs[:, 0]], normal[:, pairs[:, 1]])
    dihedral = np.degrees(np.pi - np.arccos(np.clip(cos_n, -1.0, 1.0)))
    edge = np.linalg.norm(p[:, pairs[:, 0]] - p[:, pairs[:, 1]], axis=-1)
    inradius = 3.0 * np.abs(tet_volumes(vertices, tets)) / area.sum(axis=1)
    aspect = edge.max(axis=1) / (2.0 * np.sqrt(6.0) * inradius)
    return {"min_dihedral_deg": float(dihedral.min()), "max_dihedral_deg": float(dihedral.max()),
            "max_aspect_ratio": float(aspect.max()), "mean_aspect_ratio": float(aspect.mean())}


@dataclass(frozen=True)
class CapGeometry:
    """The spherical cap of paper §3: ``radius_of_curvature`` R [m] carried by ``surface``
    ('mid', 'inner' or 'outer'), whose edge lies at ``in_plane_radius`` R_l [m] from the axis;
    ``thickness`` [m] measured along the normal. ``imperfection`` (optional) scatters the
    thickness about its nominal value, t(x) = thickness (1 + delta(x)), with delta a
    :class:`~pyotm.imperfection.ThicknessImperfection` of the reference surface's in-plane
    coordinates (polar: arc length from the pole, azimuth); the ``surface`` keeps radius R.
    ``sector_deg`` below 360 (60 or 120) models the sector 0 <= azimuth <= sector_deg of
    the cap, with the planes of mirror symmetry of its cut faces (:meth:`symmetry_planes`)."""

    radius_of_curvature: float = 0.200
    in_plane_radius: float = 0.092
    thickness: float = 0.003
    surface: str = "mid"
    imperfection: ThicknessImperfection | None = None
    sector_deg: float = 360.0

    def __post_init__(self):
        for name in ("radius_of_curvature", "in_plane_radius", "thickness"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.sector_deg not in SECTORS_DEG:
            raise ValueError(f"sector_deg must be one of {SECTORS_DEG}, got {self.sector_deg}")
        if self.surface not in ("mid", "inner", "outer"):
            raise ValueError(f"surface must be 'mid', 'inner' or 'outer', got {self.surface!r}")
        if not self.in_plane_radius < self.radius_of_curvature:
            raise ValueError(f"in_plane_radius must be below radius_of_curvature "
                             f"{self.radius_of_curvature}, got {self.in_plane_radius}")
        if not self.inner_radius > 0:
            raise ValueError(f"thickness must leave an inner surface (inner radius > 0), got "
                             f"{self.thickness} for a {self.surface} radius {self.radius_of_curvature}")

    # --- derived geometry --------------------------------------------------------------------
    @property
    def centre(self) -> np.ndarray:
        """Centre of the spheres [m]: the reference surface passes through the origin."""
        return np.array([0.0, 0.0, -self.radius_of_curvature])

    @property
    def _shift(self) -> float:
        """Fraction of the thickness between the back surface and the ``surface`` of radius R."""
        return {"mid": 0.5, "inner": 0.0, "outer": 1.0}[self.surface]

    @property
    def inner_radius(self) -> float:
        """Radius of the concave back surface (loaded by the explosive) [m], nominal thickness."""
        return self.radius_of_curvature - self._shift * self.thickness

    def local_thickness(self, x: np.ndarray) -> np.ndarray:
        """Thickness [m] of the (imperfect) shell on the normal through each point ``x`` (n, 3)."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        if self.imperfection is None or self.imperfection.rms == 0:
            return np.full(len(x), self.thickness)
        d = x - self.centre
        theta = np.arccos(np.clip(d[:, 2] / np.linalg.norm(d, axis=1), -1.0, 1.0))
        azimuth = np.arctan2(d[:, 1], d[:, 0])
        rho = self.radius_of_curvature * theta
        xy = np.stack([rho * np.cos(azimuth), rho * np.sin(azimuth)], axis=1)
        return self.thickness * (1.0 + self.imperfection(xy))

    def local_inner_radius(self, x: np.ndarray) -> np.ndarray:
        """Radius of the back surface [m] on the normal through each point ``x`` (n, 3)."""
        return self.radius_of_curvature - self._shift * self.local_thickness(x)

    @property
    def outer_radius(self) -> float:
        """Radius of the convex front surface [m]."""
        return self.inner_radius + self.thickness

    @property
    def half_angle(self) -> float:
        """Polar half-angle alpha of the cap, sin(alpha) = R_l / R [rad]."""
        return float(np.arcsin(self.in_plane_radius / self.radius_of_curvature))

    def volume(self) -> float:
        """Analytic volume of the shell segment, 2 pi / 3 (R_o^3 - R_i^3)(1 - cos alpha) [m^3],
        times sector_deg / 360 for a sector."""
        return (2 * np.pi / 3 * (self.outer_radius**3 - self.inner_radius**3)
                * (1 - np.cos(self.half_angle)) * self.sector_deg / 360.0)

    # --- mesh ----------------------------------------------------------------------------------
    def mesh(self, spacing: float, layers: int) -> tuple[np.ndarray, np.ndarray]:
        """Vertices (N, 3) and tetrahedra (M, 4) with in-plane ``spacing`` [m] (along the
        reference surface) and ``layers`` prism layers through the thickness."""
        layers = int(layers)
        if layers < 1:
            raise ValueError(f"layers must be a positive integer, got {layers}")
        R = self.radius_of_curvature
        if self.sector_deg == 360.0:
            points, triangles, _ = disk_triangulation(R * self.half_angle, spacing)
        else:
            points, triangles, _, _ = sector_triangulation(R * self.half_angle, spacing,
                                                           self.sector_deg)
        rho = np.hypot(*points.T)
        theta = rho / R
        sin_over_rho = np.sinc(theta / np.pi) / R  # sin(theta) / rho, finite at the pole
        direction = np.column_stack([points * sin_over_rho[:, None], np.cos(theta)])
        if self.imperfection is None or self.imperfection.rms == 0:
            radii = self.inner_radius + self.thickness * np.arange(layers + 1) / layers
            radii = np.broadcast_to(radii[:, None], (layers + 1, len(points)))
        else:
            t = self.thickness * (1.0 + self.imperfection(points))
            inner = self.radius_of_curvature - self._shift * t
            radii = inner[None, :] + t[None, :] * (np.arange(layers + 1) / layers)[:, None]
        vertices = self.centre + (radii[:, :, None] * direction[None]).reshape(-1, 3)
        return vertices, prism_tetrahedra(len(points), triangles, layers)

    def build(self, resolution: str | None = None, *, spacing: float | None = None,
              layers: int | None = None, density: float = DENSITY) -> Discretisation:
        """OTM discretisation at a named ``resolution`` (a key of :data:`PRESETS`) or at any
        ``spacing`` [m] and ``layers``; ``spacing`` / ``layers`` given together with a
        ``resolution`` override that preset's value. ``density`` in kg/m^3."""
        if resolution is None and (spacing is None or layers is None):
            raise ValueError("give a resolution, or both spacing and layers")
        if resolution is not None and resolution not in PRESETS:
            raise ValueError(f"resolution must be one of {sorted(PRESETS)}, got {resolution!r}")
        preset = PRESETS.get(resolution, {})
        vertices, tets = self.mesh(preset["spacing"] if spacing is None else spacing,
                                   preset["layers"] if layers is None else layers)
        return from_tetrahedra(vertices, tets, density)

    # --- named sets ------------------------------------------------------------------------------
    def _distance_from_centre(self, x: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.asarray(x) - self.centre, axis=-1)

    def back_facets(self, disc: Discretisation, tol: float | None = None) -> np.ndarray:
        """Boundary facets of the concave back surface (the explosive side), outward normals.

        A facet belongs to it when its 3 vertices lie within ``tol`` (default thickness / 100) of
        the inner sphere and its outward normal points towards the centre of the spheres.
        """
        return np.ascontiguousarray(disc.facets[self.back_facet_mask(disc, tol)])

    def back_facet_mask(self, disc: Discretisation, tol: float | None = None) -> np.ndarray:
        """(K,) bool over ``disc.facets``: the facets of :meth:`back_facets`."""
        tol = 0.01 * self.thickness if tol is None else tol
        x = disc.nodes.x
        on_sphere = np.abs(self._distance_from_centre(x) - self.local_inner_radius(x)) < tol
        f = disc.facets
        normal = np.cross(x[f[:, 1]] - x[f[:, 0]], x[f[:, 2]] - x[f[:, 0]])
        outward_radial = np.einsum("ij,ij->i", normal, x[f].mean(axis=1) - self.centre)
        return on_sphere[f].all(axis=1) & (outward_radial < 0)

    def front_nodes(self, disc: Discretisation, tol: float | None = None) -> np.ndarray:
        """Ids of the nodes on the convex front surface (within ``tol`` of the outer sphere)."""
        tol = 0.01 * self.thickness if tol is None else tol
        x = disc.nodes.x
        outer = self.local_inner_radius(x) + self.local_thickness(x)
        return np.flatnonzero(np.abs(self._distance_from_centre(x) - outer) < tol).astype(np.intc)

    def symmetry_planes(self, disc: Discretisation, tol: float | None = None):
        """The :class:`~pyotm.symmetry.SymmetryPlane` of each cut face of a sector (none for the
        whole cap): the nodes within ``tol`` (default thickness / 100) of the plane through
        the axis at azimuth 0 and at ``sector_deg``."""
        if self.sector_deg == 360.0:
            return []
        tol = 0.01 * self.thickness if tol is None else tol
        angle = np.radians(self.sector_deg)
        planes = []
        for normal in ([0.0, 1.0, 0.0], [-np.sin(angle), np.cos(angle), 0.0]):
            on = np.flatnonzero(np.abs(disc.nodes.x @ np.array(normal)) < tol)
            planes.append(SymmetryPlane(on, normal))
        return planes

    def witness_nodes(self, disc: Discretisation, radius: float | None = None,
                      band: float | None = None) -> np.ndarray:
        """Node set of eq. (14): front-surface nodes mid-way between pole and edge.

        Nodes whose distance from the axis is within ``band / 2`` of ``radius``; defaults:
        ``radius = R_l / 2`` (46 mm), ``band`` = the median in-plane spacing of the front nodes
        (one lattice spacing), which gives a ring about one spacing wide.
        """
        front = self.front_nodes(disc)
        x = disc.nodes.x[front]
        if band is None:
            band = float(np.median(cKDTree(x).query(x, k=2)[0][:, 1]))
        radius = 0.5 * self.in_plane_radius if radius is None else radius
        if not band > 0 or not radius >= 0:
            raise ValueError(f"band must be positive and radius non-negative, got {band}, {radius}")
        r = np.hypot(x[:, 0], x[:, 1])
        return front[np.abs(r - radius) <= 0.5 * band]

    def pressure_drive(self, disc: Discretisation, mode: str = "calibrated",
                       surface: str = "exposed", **parameters):
        """Explosive drive on the back facets, eqs. (6)-(8) (see :mod:`pyotm.drive`), with r the
        distance from the z axis in the reference configuration ``disc.nodes.x``.

        ``surface``: ``"exposed"`` (default) the products fill eroded material and push on the
        intact surface they reach (:class:`~pyotm.exposed_surface.ExposedSurfacePressure`);
        ``"back"``: only the back facets of intact points are loaded."""
        law = friedlander(mode, **{"R_l": self.in_plane_radius, **parameters})
        back = self.back_facet_mask(disc)
        if surface == "exposed":
            return ExposedSurfacePressure(disc.tets, disc.facets[back], disc.facet_owner[back],
                                          law, reference_x=disc.nodes.x.copy())
        if surface == "back":
            return FacetPressure(disc.facets[back], law, reference_x=disc.nodes.x.copy(),
                                 owners=disc.facet_owner[back])
        raise ValueError(f"surface = {surface!r} must be 'exposed' or 'back'")
