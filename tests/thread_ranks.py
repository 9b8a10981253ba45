"""Ranks that are threads of this process, for testing the collective code without MPI: the
collectives of :class:`pyotm.distributed.Ranks` that the writers and the fragment labelling
use, exchanged through a shared board."""

from __future__ import annotations

import threading


class ThreadRanks:
    """Rank ``rank`` of ``size`` thread ranks sharing ``board`` and ``barrier``."""

    def __init__(self, board: dict, barrier: threading.Barrier, size: int, rank: int):
        self.board, self.barrier, self.size, self.rank = board, barrier, size, rank

    @property
    def is_root(self) -> bool:
        return self.rank == 0

    def _exchange(self, value) -> list:
        """Every rank's ``value``, in rank order, on every rank."""
        self.board[self.rank] = value
        self.barrier.wait()
        values = [self.board[r] for r in range(self.size)]
        self.barrier.wait()
        return values

    def bcast(self, value):
        return self._exchange(value)[0]

    def gather(self, value):
        values = self._exchange(value)
        return values if self.is_root else None

    def allgather(self, value) -> list:
        return self._exchange(value)

    def alltoall(self, values: list) -> list:
        return [sent[self.rank] for sent in self._exchange(list(values))]

    def sum_to_all(self, array) -> None:
        """``array`` replaced by its sum over the ranks, added in rank order (so the same bits
        on every rank, as MPI's reduce to rank 0 and broadcast give them)."""
        parts = self._exchange(array.copy())
        total = parts[0].copy()
        for part in parts[1:]:
            total += part
        array[...] = total


def on_threads(size: int, action) -> list:
    """``action(ranks)`` on ``size`` thread ranks: each rank's result, or what it raised."""
    board, barrier = {}, threading.Barrier(size, timeout=60)
    results = [None] * size

    def run(rank):
        try:
            results[rank] = action(ThreadRanks(board, barrier, size, rank))
        except BaseException as exc:  # noqa: BLE001 (returned to the test)
            results[rank] = exc

    threads = [threading.Thread(target=run, args=(r,)) for r in range(size)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(120)
    assert not any(thread.is_alive() for thread in threads), "a rank hangs"
    return results
