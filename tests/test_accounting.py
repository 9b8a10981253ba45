"""The run's figures over its parts and ranks (pyotm/accounting.py): the largest over the ranks
added to what the checkpoint recorded, and every rank's own figures carried on a resume on as
many ranks."""

from pyotm.accounting import COUNTERS, combined, per_rank


def _part(wall, phases, builds, checks, epsilon, partial=0):
    return {"wall_time_s": wall, "phase_seconds": phases, "neighbour_list_builds": builds,
            "neighbour_list_checks": checks, "epsilon_list_builds": epsilon,
            "neighbour_list_partial_builds": partial}


NO_RECORD = {"wall_time_s": 0.0, "phase_seconds": {}, **{key: 0 for key in COUNTERS}}


def test_one_rank_gives_its_own_figures():
    part = _part(3.5, {"forces": 1.0, "erosion": 0.5}, 4, 9, 2)
    assert combined(NO_RECORD, [part]) == part


def test_the_run_takes_the_largest_over_the_ranks_of_each_figure():
    """Rank 1 is slower in forces, rank 0 in erosion, and only rank 1 met the neighbours phase;
    rank 0 rebuilt its lists more often and rank 1 checked them more often."""
    parts = [_part(3.0, {"forces": 1.0, "erosion": 0.75}, 5, 7, 2),
             _part(3.25, {"forces": 1.5, "erosion": 0.25, "neighbours": 0.125}, 3, 8, 2)]
    totals = combined(NO_RECORD, parts)
    assert totals == _part(3.25, {"forces": 1.5, "erosion": 0.75, "neighbours": 0.125}, 5, 8, 2)
    assert list(totals["phase_seconds"]) == ["forces", "erosion", "neighbours"]


def test_a_resume_adds_the_ranks_largest_to_the_record():
    record = {"wall_time_s": 10.0, "phase_seconds": {"erosion": 2.0, "shape functions": 4.0},
              "neighbour_list_builds": 20, "neighbour_list_checks": 30, "epsilon_list_builds": 3}
    parts = [_part(1.0, {"erosion": 0.5}, 1, 2, 1), _part(2.0, {"erosion": 0.25}, 2, 1, 1)]
    totals = combined(record, parts)
    assert totals == _part(12.0, {"erosion": 2.5, "shape functions": 4.0}, 22, 32, 4)


def test_a_run_without_erosion_has_no_epsilon_list_count():
    parts = [_part(1.0, {}, 1, 1, None), _part(1.0, {}, 1, 1, None)]
    assert combined({**NO_RECORD, "epsilon_list_builds": None}, parts)["epsilon_list_builds"] is None
    assert per_rank(None, parts, 0.0)["epsilon_list_builds"] is None


def test_every_rank_keeps_its_own_figures_across_a_resume_on_as_many_ranks():
    first = [_part(1.0, {"forces": 0.5}, 1, 2, 1), _part(1.5, {"forces": 0.75}, 3, 4, 1)]
    recorded = per_rank(None, first, since_s=0.0)
    assert recorded == {"since_s": 0.0, "wall_time_s": [1.0, 1.5],
                        "phase_seconds": {"forces": [0.5, 0.75]},
                        "neighbour_list_builds": [1, 3], "neighbour_list_checks": [2, 4],
                        "epsilon_list_builds": [1, 1], "neighbour_list_partial_builds": [0, 0]}
    second = [_part(2.0, {"forces": 1.0, "erosion": 0.25}, 1, 1, 1),
              _part(2.0, {"forces": 0.25}, 0, 1, 1)]
    assert per_rank(recorded, second, since_s=5e-6) == {
        "since_s": 0.0, "wall_time_s": [3.0, 3.5],
        "phase_seconds": {"forces": [1.5, 1.0], "erosion": [0.25, 0.0]},
        "neighbour_list_builds": [2, 3], "neighbour_list_checks": [3, 5],
        "epsilon_list_builds": [2, 2], "neighbour_list_partial_builds": [0, 0]}
    # another number of ranks: they count from the resume
    assert per_rank(None, second, since_s=5e-6)["since_s"] == 5e-6


def test_a_record_from_before_the_partial_builds_counts_them_from_the_resume():
    record = {"wall_time_s": 10.0, "phase_seconds": {}, "neighbour_list_builds": 20,
              "neighbour_list_checks": 30, "epsilon_list_builds": 3}  # no partial builds
    parts = [_part(1.0, {}, 3, 2, 1, partial=2), _part(2.0, {}, 2, 1, 1, partial=1)]
    assert combined(record, parts)["neighbour_list_partial_builds"] == 2
    recorded = {"since_s": 0.0, "wall_time_s": [1.0, 1.5], "phase_seconds": {},
                "neighbour_list_builds": [1, 3], "neighbour_list_checks": [2, 4],
                "epsilon_list_builds": [1, 1]}
    assert per_rank(recorded, parts, 5e-6)["neighbour_list_partial_builds"] == [2, 1]
