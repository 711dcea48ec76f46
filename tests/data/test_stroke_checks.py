"""Checks of hand-drawn demonstrations: strokes drawn backwards, ends apart from their goal, goals closer than
the strokes' scatter, shared starts; and the number of goals picked from the end points."""

import numpy as np
import pytest
from handdrawn import CLOSE_GOALS, THREE_GOALS, TWO_GOALS, mouse_stroke

from mamp_jax.data.kmeans import kmeans_goals
from mamp_jax.data.stroke_checks import auto_goal_count, check_strokes, reversed_strokes


def _demos(strokes):
    return [np.asarray(s, float)[:, :2] for s in strokes]


def _notes(demos, n_goals):
    goals, ids = kmeans_goals(np.stack([d[-1] for d in demos]), n_goals)
    return check_strokes(demos, goals, ids, labels=[f"demo_{i:03d}.npy" for i in range(len(demos))])


def test_a_clean_two_goal_drawing_has_no_findings():
    assert _notes(_demos(TWO_GOALS), 2) == []


def test_the_stroke_drawn_backwards_is_named_with_the_goal_it_drags():
    demos = _demos(THREE_GOALS)
    assert reversed_strokes(demos) == [len(demos) - 1]
    notes = _notes(demos, 3)
    kinds = {n.kind: n for n in notes}
    assert set(kinds) == {"reversed", "far_end"}
    assert "demo_011.npy" in kinds["reversed"].message and "wrong way" in kinds["reversed"].message
    # Its end pulls its goal's centroid: the message says by how much.
    assert kinds["far_end"].items == (11,) and "moves" in kinds["far_end"].message


def test_goals_within_the_ends_scatter_and_shared_starts_are_reported():
    # Two end clusters 30 px apart, each end about 10 px from its cluster's centroid.
    ends = [(285, 190), (285, 210), (275, 200), (315, 190), (315, 210), (325, 200)]
    starts = [(50, 50), (50, 350), (30, 200), (550, 50), (550, 350), (570, 200)]
    wide = [mouse_stroke(s, e, seed=i, end_scatter=0.0) for i, (s, e) in enumerate(zip(starts, ends))]
    notes = _notes(_demos(wide), 2)
    assert [n.kind for n in notes] == ["close_goals"] and notes[0].items == (0, 1)
    shared = [mouse_stroke((100, 100), (300, 300), 1), mouse_stroke((102, 101), (500, 100), 2),
              mouse_stroke((400, 380), (300, 300), 3), mouse_stroke((560, 300), (500, 100), 4)]
    notes = _notes(_demos(shared), 2)
    assert [n.kind for n in notes] == ["shared_start"] and notes[0].items == (0, 1)


@pytest.mark.parametrize("strokes, expected", [(TWO_GOALS, 2), (THREE_GOALS, 3), (CLOSE_GOALS, 2),
                                               (TWO_GOALS[:6], 1)])
def test_auto_goal_count_finds_the_drawn_goals(strokes, expected):
    assert auto_goal_count(_demos(strokes)) == expected


def test_the_backwards_stroke_does_not_make_a_goal_of_its_own():
    """Without the reversed-stroke rule, its lone end would be the best third cluster of a two-goal drawing."""
    two = list(TWO_GOALS[:6]) + list(TWO_GOALS[6:])
    backwards = mouse_stroke((190, 210), (300, 380), 7)  # from goal 0 outwards
    assert auto_goal_count(_demos(two + [backwards])) == 2


@pytest.mark.slow  # a whole training; the checks themselves are unit-tested above
def test_train_with_auto_goals_names_the_backwards_stroke_on_stderr_and_in_metrics(tmp_path, capsys):
    import json

    from handdrawn import write_set

    from mamp_jax.cli import main

    spec = write_set(tmp_path / "drawing", THREE_GOALS)
    out = tmp_path / "run"
    assert main(["train", "--data", spec, "--goals", "auto", "--preset", "tiny", "--iterations", "20", "--out",
                 str(out), "--no-progress", "--set", "grid=4", "grid_steps=5"]) == 0
    err = capsys.readouterr().err
    assert "--goals auto: 3 goals" in err
    assert json.loads((out / "config.json").read_text())["config"]["n_goals"] == 3
    assert "note: demo_011.npy starts where other demonstrations end" in err
    notes = json.loads((out / "metrics.json").read_text())["data"]["notes"]
    assert [(n["kind"], n["items"]) for n in notes] == [("reversed", [11]), ("far_end", [11])]
