"""Nodal neighbourhoods of the material points (Algorithm 1, line 9) as Verlet lists.

A material point's list holds every node within ``support + skin`` of it, found with scipy's
``cKDTree``. The lists stay valid while no node has moved relative to a material point by more
than the skin allows since the last build: a node that was farther than ``support + skin`` can
have come within ``support`` only if ``|u_a - u_p| > skin``, and
``|u_a - u_p| <= max_a |u_a - u_mean| + |u_p - u_mean|`` for any common translation ``u_mean``
(the mean nodal displacement, so that a body in flight does not trigger rebuilds). Only when
that bound exceeds what is left of a point's skin (its support radius may grow) are the lists
rebuilt. The transposed lists (node -> CSR entries) are kept for the race-free nodal gather
of ``fortran/assembly.f90``.
"""

from __future__ import annotations

import numpy as np

from .maxent import ball_neighbours


class NodalNeighbourhoods:
    """Verlet lists of nodes around material points, in CSR form (0-based, ``np.intc``).

    Attributes after :meth:`update`: ``indptr (M+1,)``, ``indices (nnz,)`` node ids of each
    material point in increasing order; ``node_ptr (N+1,)``, ``entry (nnz,)``, ``entry_row (nnz,)``:
    for node ``a`` the CSR entries ``entry[node_ptr[a]:node_ptr[a+1]]`` that refer to it, and
    their material points ``entry_row`` (increasing). ``builds`` counts rebuilds.
    """

    def __init__(self, skin: float = 0.3, threads: int | None = None):
        if not skin >= 0:
            raise ValueError(f"skin = {skin!r} must be >= 0 (a fraction of the support radius)")
        self.skin = float(skin)
        self.workers = -1 if threads is None else int(threads)
        self.builds = 0
        self._x_nodes = self._x_points = self._radius = None

    def update(self, x_nodes: np.ndarray, x_points: np.ndarray, support_radius: np.ndarray) -> bool:
        """Make the lists valid for the current positions; return True if they were rebuilt.

        ``support_radius (M,)`` [m]: the max-ent support radius of each material point.
        """
        if self._x_nodes is None or self._needs_rebuild(x_nodes, x_points, support_radius):
            self._build(x_nodes, x_points, support_radius)
            return True
        return False

    def _needs_rebuild(self, x_nodes, x_points, support_radius) -> bool:
        if len(x_nodes) != len(self._x_nodes) or len(x_points) != len(self._x_points):
            return True
        u_nodes = x_nodes - self._x_nodes
        u_mean = u_nodes.mean(axis=0)
        node_move = np.sqrt(np.max(np.sum((u_nodes - u_mean) ** 2, axis=1)))
        point_move = np.sqrt(np.sum((x_points - self._x_points - u_mean) ** 2, axis=1))
        # what is left of each point's skin once the growth of its own support radius is paid for
        slack = self._radius * (1 + self.skin) - support_radius
        return bool(np.any(node_move + point_move > slack))

    def _build(self, x_nodes, x_points, support_radius) -> None:
        radius = np.asarray(support_radius, dtype=np.float64)
        self.indptr, self.indices = ball_neighbours(x_nodes, x_points, radius * (1 + self.skin),
                                                    workers=self.workers)
        counts = np.diff(self.indptr)
        self.entry = np.argsort(self.indices, kind="stable").astype(np.intc)
        self.entry_row = np.repeat(np.arange(len(x_points), dtype=np.intc), counts)[self.entry]
        self.node_ptr = np.zeros(len(x_nodes) + 1, dtype=np.intc)
        np.cumsum(np.bincount(self.indices, minlength=len(x_nodes)), out=self.node_ptr[1:])
        self._x_nodes, self._x_points = x_nodes.copy(), x_points.copy()
        self._radius = radius.copy()
        self.builds += 1
