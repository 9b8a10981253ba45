"""From a tetrahedral mesh to the OTM discretisation: nodes at the vertices, material points at
the barycentres (paper Fig. 1, eq. 1), and the boundary facets that carry tractions.

Also a structured box mesher for tests and benchmarks.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import permutations

import numpy as np

from .state import MaterialPoints, Nodes


@dataclass
class Discretisation:
    """Nodes, material points and the tetrahedral mesh they came from.

    tets : (M, 4) vertex ids of the tetrahedron of each material point (positively oriented).
    facets : (K, 3) vertex ids of the boundary triangles, ordered so that
    ``(x1 - x0) x (x2 - x0)`` is the outward normal.
    facet_owner : (K,) the material point (tetrahedron) each boundary facet belongs to.
    """

    nodes: Nodes
    material_points: MaterialPoints
    tets: np.ndarray
    facets: np.ndarray
    facet_owner: np.ndarray


def tet_volumes(vertices: np.ndarray, tets: np.ndarray) -> np.ndarray:
    """Signed volumes of tetrahedra, positive for positive orientation [m^3]."""
    a, b, c, d = (vertices[tets[:, i]] for i in range(4))
    return np.einsum("ij,ij->i", np.cross(b - a, c - a), d - a) / 6.0


def edge_length_range(vertices: np.ndarray, tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lengths of the shortest and of the longest of the 6 edges of each tetrahedron [m]."""
    x = vertices[tets]
    pairs = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    lengths = np.array([np.linalg.norm(x[:, i] - x[:, j], axis=1) for i, j in pairs])
    return lengths.min(axis=0), lengths.max(axis=0)


def boundary_facets(tets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangles that belong to one (positively oriented) tetrahedron only, ordered so that
    their normals point outwards, and the index of that tetrahedron: ``(facets, owner)``."""
    local = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])  # face opposite vertex i
    faces = tets[:, local].reshape(-1, 3)
    key = np.sort(faces, axis=1)
    _, first, counts = np.unique(key, axis=0, return_index=True, return_counts=True)
    kept = np.sort(first[counts == 1])
    return np.ascontiguousarray(faces[kept], dtype=np.intc), (kept // 4).astype(np.intc)


def from_tetrahedra(vertices, tets, density: float) -> Discretisation:
    """Build the OTM discretisation of a tetrahedral mesh of a body of uniform ``density`` [kg/m^3].

    Tetrahedra of negative orientation are reoriented; degenerate ones raise ``ValueError``.
    The nodal spacing ``h_p`` of a material point is the longest edge of its tetrahedron over
    sqrt(3): the cell size of a Kuhn-split cube lattice, and, on a layered shell mesh, set by the
    in-plane spacing rather than by the thinner layers (so that the max-ent support reaches the
    in-plane neighbours). Its CFL length ``length0`` is the shortest edge of its tetrahedron.
    """
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    tets = np.ascontiguousarray(tets, dtype=np.intc)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f"vertices must have shape (N, 3), got {vertices.shape}")
    if tets.ndim != 2 or tets.shape[1] != 4 or tets.min() < 0 or tets.max() >= len(vertices):
        raise ValueError("tets must have shape (M, 4) with vertex ids in [0, N)")
    if not density > 0:
        raise ValueError(f"density must be positive, got {density}")
    volume = tet_volumes(vertices, tets)
    flip = volume < 0
    tets[flip] = tets[flip][:, [1, 0, 2, 3]]
    volume = np.abs(volume)
    scale = np.ptp(vertices, axis=0).max() ** 3
    if np.any(volume <= 1e-14 * scale):
        raise ValueError(f"tets: {np.count_nonzero(volume <= 1e-14 * scale)} degenerate tetrahedra")
    shortest, longest = edge_length_range(vertices, tets)
    material_points = MaterialPoints.undeformed(vertices[tets].mean(axis=1), volume, density,
                                                spacing=longest / np.sqrt(3.0), length0=shortest)
    return Discretisation(Nodes.at_rest(vertices), material_points, tets, *boundary_facets(tets))


def box_mesh(lengths, cells) -> tuple[np.ndarray, np.ndarray]:
    """Structured tetrahedral mesh of the box [0, Lx] x [0, Ly] x [0, Lz].

    Each of the ``cells = (nx, ny, nz)`` hexahedra is split into the 6 Kuhn tetrahedra that share
    its main diagonal; the split is the same in every cell, so the mesh is conforming.
    Returns ``(vertices (N, 3), tets (6 nx ny nz, 4))``.
    """
    lengths = np.asarray(lengths, dtype=np.float64)
    nx, ny, nz = (int(c) for c in cells)
    if lengths.shape != (3,) or np.any(lengths <= 0):
        raise ValueError(f"lengths must be three positive numbers, got {lengths}")
    if min(nx, ny, nz) < 1:
        raise ValueError(f"cells must be three positive integers, got {cells}")
    grid = np.stack(np.meshgrid(*(np.linspace(0, L, n + 1) for L, n in zip(lengths, (nx, ny, nz))),
                                indexing="ij"), axis=-1)
    vertices = grid.reshape(-1, 3)

    def vid(i, j, k):
        return (i * (ny + 1) + j) * (nz + 1) + k

    i, j, k = (a.ravel() for a in np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"))
    tets = []
    for order in permutations(range(3)):
        corner = np.zeros(3, dtype=int)
        path = [corner.copy()]
        for axis in order:
            corner[axis] += 1
            path.append(corner.copy())
        tets.append(np.stack([vid(i + o[0], j + o[1], k + o[2]) for o in path], axis=1))
    return vertices, np.concatenate(tets).astype(np.intc)
