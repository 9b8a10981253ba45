"""A pressure that follows the surface of the intact material exposed to the detonation products.

The explosive's products push on the shell's back surface (eqs. 6-8). When material points
there erode, the products fill the eroded volume (eroded material has no strength: paper §2.2)
and push on the intact material they now reach. :class:`ExposedSurfacePressure` loads

- the faces of the loaded boundary (the back surface) whose tetrahedron is intact, and
- every internal face between an intact tetrahedron and an eroded one that the products reach:
  an eroded tetrahedron connected to the loaded boundary through eroded tetrahedra,

each with the pressure ``law.pressure(r, t)`` at the reference distance ``r`` of the face from the
axis, as a follower load on its current area (:class:`pyotm.drive.FacetPressure`). Eroded
material itself is never pushed, and nor are cracks inside the shell that the products cannot
reach. A uniform pressure on an eroded pocket thus gives the same net force as on the intact
back surface (the pocket is a closed surface with it), and a perforation loses the pressure of
the faces it removed.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .drive import FacetPressure

#: the face of a tetrahedron (0, 1, 2, 3) opposite vertex i, ordered with an outward normal for
#: a positively oriented tetrahedron (as in ``discretisation.boundary_facets``)
LOCAL_FACES = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])


class ExposedSurfacePressure(FacetPressure):
    """``law.pressure(r, t)`` on the loaded boundary facets and on the intact faces that the
    products reach through eroded tetrahedra (see the module docstring): a
    :class:`~pyotm.drive.FacetPressure` whose facets follow the erosion mask.

    tets : (M, 4) positively oriented tetrahedra (material point ``p`` is tetrahedron ``p``).
    facets, owners : (K, 3) outward-oriented boundary triangles that carry the load initially
    (e.g. the back surface) and the tetrahedron of each.
    law, axis_origin, axis_direction, reference_x : as in :class:`~pyotm.drive.FacetPressure`.

    The solver calls :meth:`add_nodal_forces` with the erosion mask ``failed``; ``facets`` are
    recomputed whenever that mask changes (they depend on the mask alone, so a restarted run
    loads the same faces as an uninterrupted one).
    """

    def __init__(self, tets, facets, owners, law, axis_origin=(0.0, 0.0, 0.0),
                 axis_direction=(0.0, 0.0, 1.0), reference_x=None):
        tets = np.asarray(tets)
        if tets.ndim != 2 or tets.shape[1] != 4:
            raise ValueError(f"tets must have shape (M, 4), got {tets.shape}")
        self.n_tets = len(tets)
        largest = np.iinfo(np.intc).max
        if 4 * self.n_tets > largest or (tets.size and tets.max() > largest):
            raise ValueError(f"{self.n_tets} tetrahedra are more than 32-bit face ids can hold")
        # local face f is face f % 4 of tetrahedron f // 4; 32-bit ids (the whole body's faces
        # are on every rank of a distributed run: 24 bytes a point, not 48)
        self.faces = np.ascontiguousarray(tets[:, LOCAL_FACES].reshape(-1, 3), dtype=np.intc)
        self.neighbour, self.opposite = _face_neighbours(self.faces)
        self.loaded_boundary = np.zeros(len(self.faces), dtype=bool)
        self.loaded_boundary[_local_face_ids(tets, facets, owners)] = True
        self._reference_x = None if reference_x is None else np.array(reference_x, np.float64)
        self._failed = np.zeros(self.n_tets, dtype=bool)
        self._region_of = None  # (mask, region) of the last products_region call
        self._loaded_of = None  # (that mask, loaded) of the last loaded_faces call
        super().__init__(self.faces[self.loaded_faces(self._failed)], law, axis_origin,
                         axis_direction, self._reference_x)

    def products_region(self, failed: np.ndarray) -> np.ndarray:
        """(M,) bool: the eroded tetrahedra the products reach (connected to the loaded boundary
        through eroded tetrahedra). Failure is final, so the region only grows: when ``failed``
        holds the mask of the last call, the region is grown from it by a breadth-first search
        from the new failures that touch it or the loaded boundary (:meth:`_grown_region`);
        otherwise it is found whole (:meth:`_whole_region`). Both give the same set."""
        last = self._region_of
        if last is not None and not np.any(last[0] & ~failed):
            region = self._grown_region(last[0], last[1], failed)
        else:
            region = self._whole_region(failed)
        self._region_of = (failed.copy(), region)
        return region.copy()

    def _grown_region(self, failed_before, region_before, failed) -> np.ndarray:
        """The region for ``failed``, a superset of ``failed_before`` whose region it grows."""
        region = region_before.copy()
        neighbours = self.neighbour.reshape(-1, 4)
        new = np.flatnonzero(failed & ~failed_before)
        if not len(new):
            return region
        around = neighbours[new]
        touches = ((around >= 0) & region[np.maximum(around, 0)]).any(axis=1)
        frontier = new[touches | self.loaded_boundary.reshape(-1, 4)[new].any(axis=1)]
        region[frontier] = True
        while len(frontier):
            candidates = neighbours[frontier].ravel()
            candidates = candidates[candidates >= 0]
            frontier = np.unique(candidates[failed[candidates] & ~region[candidates]])
            region[frontier] = True
        return region

    def _whole_region(self, failed: np.ndarray) -> np.ndarray:
        """The region by scipy's ``connected_components`` with one extra vertex, the products,
        joined to every eroded tetrahedron on the loaded boundary."""
        owner = np.arange(len(self.faces), dtype=np.intc) // 4  # the tetrahedron of each face
        inner = (self.neighbour >= 0) & failed[owner] & failed[np.maximum(self.neighbour, 0)]
        sources = np.unique(owner[self.loaded_boundary & failed[owner]])
        m = self.n_tets
        rows = np.concatenate([owner[inner], sources])
        cols = np.concatenate([self.neighbour[inner], np.full(len(sources), m)])
        graph = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(m + 1, m + 1))
        _, label = connected_components(graph, directed=False)
        return failed & (label[:m] == label[m])

    def loaded_faces(self, failed: np.ndarray) -> np.ndarray:
        """Local face ids (into ``faces``) that carry the pressure for the erosion mask ``failed``.

        A face f is loaded when its tetrahedron is intact and it is on the loaded boundary or
        its other side is in the products' region, so it can change only where ``failed`` or
        the region changed at its own tetrahedron or at its neighbour. When ``failed`` grows
        the mask of the last call, only those faces are evaluated again (the faces of the
        tetrahedra that changed, and the faces opposite them); otherwise every face. Both give
        the same faces."""
        last, region_before = self._loaded_of, self._region_of
        region = self.products_region(failed)
        if (last is not None and region_before is not None and last[0] is region_before[0]
                and not np.any(last[0] & ~failed)):
            loaded = last[1]
            changed = np.flatnonzero((failed & ~region_before[0]) | (region & ~region_before[1]))
            own = (4 * changed[:, None] + np.arange(4)).ravel()
            opposite = self.opposite[own]
            faces = np.concatenate([own, opposite[opposite >= 0]])
            loaded[faces] = self._is_loaded(faces, failed, region)
        else:
            loaded = self._is_loaded(slice(None), failed, region)
        self._loaded_of = (self._region_of[0], loaded)
        return np.flatnonzero(loaded)

    def _is_loaded(self, faces, failed: np.ndarray, region: np.ndarray) -> np.ndarray:
        """Whether each of the local ``faces`` carries the pressure (see :meth:`loaded_faces`)."""
        neighbour = self.neighbour[faces]
        exposed = (neighbour >= 0) & region[np.maximum(neighbour, 0)]
        face_ids = np.arange(len(self.faces), dtype=np.intc)[faces] if isinstance(faces, slice) \
            else faces
        return ~failed[face_ids // 4] & (self.loaded_boundary[faces] | exposed)

    def add_nodal_forces(self, t: float, x: np.ndarray, f: np.ndarray, failed=None) -> None:
        """Add the nodal forces at time ``t`` [s], positions ``x`` (N, 3) [m] to ``f`` (N, 3) [N]
        in place, for the erosion mask ``failed`` (M,) bool (None: nothing eroded)."""
        self.loaded_facets(failed)
        super().add_nodal_forces(t, x, f)

    def loaded_facets(self, failed=None) -> np.ndarray:
        """(k, 3) the faces loaded for the erosion mask ``failed`` (None: nothing eroded),
        made the facets of the pressure."""
        failed = np.zeros(self.n_tets, dtype=bool) if failed is None else np.asarray(failed, bool)
        if failed.shape != (self.n_tets,):
            raise ValueError(f"failed must have shape ({self.n_tets},), got {failed.shape}")
        if not np.array_equal(failed, self._failed):
            self._failed = failed.copy()
            self._set_facets(self.faces[self.loaded_faces(failed)], self._reference_x)
        return self.facets


def _face_neighbours(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(4M,) np.intc for every local face, the tetrahedron on its other side, and the local face
    there (the same triangle); -1 on the boundary."""
    key = np.sort(faces, axis=1)
    order = np.lexsort(key.T[::-1])
    sorted_key = key[order]
    same = np.all(sorted_key[1:] == sorted_key[:-1], axis=1)
    opposite = np.full(len(faces), -1, dtype=np.intc)
    first = order[:-1][same]
    second = order[1:][same]
    opposite[first], opposite[second] = second, first
    neighbour = np.where(opposite >= 0, opposite // 4, -1).astype(np.intc)
    return neighbour, opposite


def _local_face_ids(tets: np.ndarray, facets, owners) -> np.ndarray:
    """Local face ids ``4 owner + i`` of the boundary ``facets`` (K, 3) of tetrahedra ``owners``."""
    facets = np.asarray(facets)
    owners = np.asarray(owners, dtype=np.intp)
    if facets.ndim != 2 or facets.shape[1] != 3 or owners.shape != (len(facets),):
        raise ValueError(f"facets (K, 3) and owners (K,) expected, got {facets.shape} and "
                         f"{owners.shape}")
    candidates = np.sort(tets[owners][:, LOCAL_FACES], axis=2)  # (K, 4, 3)
    match = np.all(candidates == np.sort(facets, axis=1)[:, None, :], axis=2)
    if not np.all(match.sum(axis=1) == 1):
        raise ValueError("every facet must be a face of its owner tetrahedron")
    return 4 * owners + np.argmax(match, axis=1)
