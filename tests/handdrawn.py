"""Hand-drawn-style demonstration sets, in canvas pixels as the recorder page saves them (600 x 400, y up).

A mouse stroke is sampled every 16 ms at whole pixels; its speed rises and falls unevenly, the hand wobbles
across the path, and the end lands a few pixels from where it was aimed. Each set is a list of strokes
``[[x, y, t_ms], ...]`` for :func:`mamp_jax.web.demos.clean_strokes` (what the page sends);
:func:`write_set` saves one as the recorder does (``demo_NNN.npy`` + ``recording.json``).
"""

from __future__ import annotations

import numpy as np

CANVAS = (600, 400)


def mouse_stroke(start, end, seed: int, bend: float = 40.0, loop: bool = False, duration_ms: float = 900.0,
                 end_scatter: float = 3.0):
    """One stroke from ``start`` towards ``end`` (pixels): a bent path, optionally with a loop half-way, an
    uneven bell-shaped speed, sideways wobble, and an end point ``end_scatter`` pixels (std) off the aim."""
    rng = np.random.default_rng(seed)
    start, end = np.asarray(start, float), np.asarray(end, float) + rng.normal(0.0, end_scatter, 2)
    n = int(duration_ms / 16.0)
    # Progress along the path: a minimum-jerk profile with a noisy time warp (uneven speed).
    tau = np.cumsum(np.abs(1.0 + 0.6 * rng.standard_normal(n)))
    tau = (tau - tau[0]) / (tau[-1] - tau[0])
    s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
    chord = end - start
    normal = np.array([-chord[1], chord[0]]) / np.linalg.norm(chord)
    path = start + s[:, None] * chord + (bend * np.sin(np.pi * s) * rng.uniform(0.6, 1.4))[:, None] * normal
    if loop:
        phase = np.clip((s - 0.35) / 0.3, 0.0, 1.0) * 2 * np.pi
        radius = 0.12 * np.linalg.norm(chord)
        path = path + radius * np.stack([np.sin(phase), 1.0 - np.cos(phase)], -1) @ np.stack([chord / np.linalg.norm(
            chord), normal])
    wobble = np.cumsum(rng.normal(0.0, 0.5, (n, 2)), axis=0)
    wobble -= np.linspace(0.0, 1.0, n)[:, None] * wobble[-1]  # keeps the start and the end
    points = np.round(path + wobble)
    t = 16.0 * np.arange(n)
    return np.column_stack([points, t]).tolist()


def _fan(starts, goal, seed0, **kw):
    return [mouse_stroke(s, goal, seed0 + i, bend=(-1) ** i * 35.0, **kw) for i, s in enumerate(starts)]


# Two goals, twelve strokes: six from each side of the canvas.
TWO_GOALS = (_fan([(40, 370), (30, 250), (60, 120), (40, 30), (200, 380), (210, 20)], (190, 210), 0)
             + _fan([(560, 370), (575, 240), (540, 110), (565, 30), (400, 385), (390, 15)], (420, 190), 100))

# Three goals, twelve strokes; one stroke of the third goal drawn the wrong way (from its goal outwards),
# two with a loop.
_THIRD = _fan([(150, 30), (300, 20), (450, 35)], (300, 130), 300)
_THIRD.append(mouse_stroke((300, 130), (230, 40), 399))  # reversed: ends where the others start
THREE_GOALS = (_fan([(30, 380), (40, 260), (200, 390), (120, 330)], (150, 280), 200, loop=False)
               + _fan([(570, 380), (560, 250), (400, 390)], (450, 290), 250)
               + [mouse_stroke((580, 330), (450, 290), 260, loop=True)]
               + _THIRD)

# The same drawing with that stroke drawn the right way (towards its goal): the set the data check asks for.
THREE_GOALS_REDRAWN = THREE_GOALS[:-1] + [mouse_stroke((230, 40), (300, 130), 399)]

# Two goals 40 pixels apart, their strokes from overlapping start regions.
CLOSE_GOALS = (_fan([(60, 350), (80, 60), (120, 220)], (290, 200), 500)
               + _fan([(540, 340), (520, 70), (480, 210)], (330, 200), 600))


def write_set(out_dir, strokes, canvas=CANVAS):
    """Saves ``strokes`` into ``out_dir`` as the recorder does; returns the ``files:`` data spec."""
    from mamp_jax.web.demos import clean_strokes, demo_spec, save_recording

    save_recording(out_dir, clean_strokes(strokes), canvas)
    return demo_spec(out_dir)
