"""Fragments labelled across ranks: the connected components of the overlap graph of paper §4
(:mod:`pyotm.fragments`) over the intact material points of every rank, each rank holding only
its own (docs/parallel.md, "Fragments across ranks").

Two intact points overlap where their distance is below the sum of their radii, so at most
twice the largest radius ``r_max`` of the body apart. Each rank sends the intact points that
lie within ``2 r_max`` of the box bounding another rank's intact points to that rank (ghosts:
position, volume, global id); every overlap of one of that rank's points with a point of
another rank is then within its view. A rank labels the components of its own points and
ghosts by the least global id in each (:func:`pyotm.fragments.overlap_components`), and those of
one fragment seen from several ranks are joined on rank 0 from the links each rank
reports: every ghost to the label of its component there, and every point it sent to the label
of its own component. A fragment thus gets one label, its least global id in the joined set,
on every rank, whatever the split.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .fragments import Fragments, find_fragments, overlap_components


def fragment_components(ranks, positions: np.ndarray, volumes: np.ndarray, failed: np.ndarray,
                        global_ids: np.ndarray) -> np.ndarray:
    """(M,) np.int64: a label of the fragment of each of this rank's points (positions (M, 3)
    [m], volumes (M,) [m^3], failed (M,) bool, global_ids (M,) their ids in the body), the same
    on every rank for the points of one fragment; -1 for failed points. ``ranks``:
    :class:`pyotm.distributed.Ranks` (every rank calls it)."""
    intact = np.flatnonzero(~np.asarray(failed))
    x = np.ascontiguousarray(positions[intact], dtype=np.float64)
    vol = np.asarray(volumes, dtype=np.float64)[intact]
    ids = np.asarray(global_ids, dtype=np.int64)[intact]
    radius = np.cbrt(3.0 * vol / (4.0 * np.pi))
    reach = 2.0 * max(ranks.allgather(float(radius.max(initial=0.0))))
    boxes = ranks.allgather((x.min(axis=0), x.max(axis=0)) if len(x) else None)
    sent = np.zeros(len(x), dtype=bool)
    outgoing = []
    for rank, box in enumerate(boxes):
        if rank == ranks.rank or box is None:
            outgoing.append(None)
            continue
        near = np.all((x >= box[0] - reach) & (x <= box[1] + reach), axis=1)
        sent |= near
        outgoing.append((x[near], vol[near], ids[near]))
    ghosts = [g for g in ranks.alltoall(outgoing) if g is not None]
    seen_x = np.concatenate([x, *(g[0] for g in ghosts)]).reshape(-1, 3)
    seen_vol = np.concatenate([vol, *(g[1] for g in ghosts)])
    seen_ids = np.concatenate([ids, *(g[2] for g in ghosts)])
    n_components, component = overlap_components(seen_x, seen_vol)
    least = np.full(n_components, np.iinfo(np.int64).max)
    np.minimum.at(least, component, seen_ids)
    label = least[component]
    own = len(x)
    links = np.concatenate([np.stack([label[own:], seen_ids[own:]], axis=1),
                            np.stack([label[:own][sent], ids[sent]], axis=1)]).astype(np.int64)
    every_rank = ranks.gather(links)
    keys, roots = ranks.bcast(_joined(every_rank) if ranks.is_root else None)
    labels = label[:own]
    if len(keys):
        at = np.minimum(np.searchsorted(keys, labels), len(keys) - 1)
        linked = keys[at] == labels
        labels = np.where(linked, roots[at], labels)
    out = np.full(len(failed), -1, dtype=np.int64)
    out[intact] = labels
    return out


def _joined(links: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The labels named in ``links`` (every rank's (k, 2) pairs of ids of one fragment), sorted,
    and the least id of the set each is joined to."""
    pairs = np.concatenate([np.asarray(p, dtype=np.int64).reshape(-1, 2) for p in links])
    if not len(pairs):
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    keys, index = np.unique(pairs, return_inverse=True)
    index = index.reshape(-1, 2)
    n = len(keys)
    graph = coo_matrix((np.ones(len(index), dtype=np.int8), (index[:, 0], index[:, 1])),
                       shape=(n, n))
    _, component = connected_components(graph, directed=False)
    least = np.full(component.max(initial=-1) + 1, np.iinfo(np.int64).max)
    np.minimum.at(least, component, keys)
    return keys, least[component]


def body_fragments(sim) -> Fragments:
    """The fragments of the body of ``sim`` (a :class:`pyotm.solver.Simulation`) in its
    current state: one process's :func:`~pyotm.fragments.find_fragments` of its points, or on
    several ranks those of the ranks' own points labelled across the ranks
    (:func:`fragment_components`), with the table every rank holds (every rank calls it)."""
    mp = sim.material_points
    if not sim.distributed:
        return find_fragments(mp.x, mp.volume, mp.failed)
    own = fragment_components(sim.ranks, mp.x, mp.volume, mp.failed,
                              sim.global_ids(np.arange(len(mp))))
    return find_fragments(mp.x, mp.volume, mp.failed, components=own, ranks=sim.ranks)
