"""Crossings between demonstrations of different goals (mamp_jax.data.crossings)."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mamp_jax.config import preset
from mamp_jax.data.crossings import count_crossings, crossing_pairs
from mamp_jax.prepared import prepare_spec
from mamp_jax.run_metrics import data_crossings

ROOT = Path(__file__).resolve().parents[2]


def _crossings_by_parameters(a, b):
    """Independent count: solve p + t r = q + u s for every pair of segments, 0 < t, u < 1."""
    n = 0
    for p, p_end in zip(a[:-1], a[1:]):
        for q, q_end in zip(b[:-1], b[1:]):
            r, s = p_end - p, q_end - q
            det = r[0] * s[1] - r[1] * s[0]
            if det == 0:
                continue
            t = ((q - p)[0] * s[1] - (q - p)[1] * s[0]) / det
            u = ((q - p)[0] * r[1] - (q - p)[1] * r[0]) / det
            n += 0 < t < 1 and 0 < u < 1
    return n


def test_an_x_crosses_once_and_touching_or_parallel_paths_do_not_cross():
    assert count_crossings([[0, 0], [1, 1]], [[0, 1], [1, 0]]) == 1
    assert count_crossings([[0, 0], [1, 0]], [[0.5, 0], [0.5, 1]]) == 0  # a T: ends on the other path
    assert count_crossings([[0, 0], [1, 0]], [[0, 1], [1, 1]]) == 0
    assert count_crossings([[0, 0], [1, 0]], [[5, 5], [6, 6]]) == 0  # boxes apart


def test_a_sine_crosses_its_axis_at_each_interior_zero():
    x = np.linspace(0.1, 5 * np.pi - 0.1, 2000)  # more points than one block of segments
    wave, axis = np.stack([x, np.sin(x)], 1), np.stack([x, np.zeros_like(x)], 1)
    assert count_crossings(wave, axis) == 4
    assert count_crossings(axis, wave) == 4


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 10_000), st.integers(2, 40), st.integers(2, 40))
def test_count_matches_a_per_segment_solve_on_random_walks(seed, n, m):
    rng = np.random.default_rng(seed)
    a, b = np.cumsum(rng.normal(size=(n, 2)), 0), np.cumsum(rng.normal(size=(m, 2)), 0)
    assert count_crossings(a, b) == _crossings_by_parameters(a, b)


def test_crossing_pairs_counts_only_demonstrations_of_different_goals():
    rising, falling, rising_again = (np.array(p, float) for p in ([[0, 0], [1, 1]], [[0, 1], [1, 0]],
                                                                  [[0, 0.1], [1, 1.1]]))
    demos = [rising, falling, rising_again]
    assert crossing_pairs(demos, [0, 1, 0]) == [(0, 1, 1), (1, 2, 1)]
    assert crossing_pairs(demos, [0, 0, 0]) == []
    with pytest.raises(ValueError, match="3 demonstrations but 2 goal ids"):
        crossing_pairs(demos, [0, 1])
    with pytest.raises(ValueError, match=r"planar paths.*\(2, 3\)"):
        count_crossings(np.zeros((2, 3)), rising)


@pytest.mark.skipif(not (ROOT.parent / "shared" / "datasets" / "lair").is_dir(), reason="LAIR demonstrations "
                    "not found in ../shared")
def test_table1_thesis_groups_have_no_crossing_goals_and_the_cross_groups_do(experiment):
    """The demos of Table 1's "2" and "3" groups never cross another goal's (as the thesis' recordings), with
    their starts next to another goal's paths; the "-cross" groups are the mixes whose shapes overlap."""
    table1 = experiment("table1")
    groups, lair = table1.DATASETS, table1.LAIR
    for group in ("2", "3", "2-cross", "3-cross"):
        n_goals, specs = groups[group]
        config = preset("table", "multi_condor").replace(n_goals=n_goals)
        for spec in specs:
            if not spec.startswith("mix:"):
                continue
            prepared = prepare_spec(spec.format(lair=lair), config)
            report = data_crossings(prepared)
            assert report["pairs_of_different_goals"] > 0, spec
            if group.endswith("-cross"):
                assert report["crossing_pairs"] > 0, spec
            else:
                assert report["crossing_pairs"] == 0, spec
                # ... and yet a start of one goal's demos lies near another goal's path (within 5 % of the box)
                demos = [d[:n] for d, n in zip(prepared.demos, prepared.lengths)]
                ids = np.asarray(prepared.dataset.goal_ids)
                diagonal = np.linalg.norm(np.ptp(np.concatenate(demos), axis=0))
                gaps = [min(np.min(np.linalg.norm(o - d[0], axis=-1)) for o, j in zip(demos, ids) if j != i)
                        for d, i in zip(demos, ids)]
                assert min(gaps) < 0.05 * diagonal, (spec, min(gaps) / diagonal)
