"""Strokes drawn on the recorder page's canvas, shared by the web tests (pixels, y up, ms)."""

import numpy as np

CANVAS = {"width": 640, "height": 480}
TRAIN = {"method": "multi_condor", "goals": 2, "preset": "tiny", "iterations": 200,
         "set": "threshold=10 end_at_goal=true grid_steps=200 learning_rate=1e-3"}


def stroke(start, end, n=30, t0=1000.0):
    """``n`` points ``[x, y, t_ms]`` on a bent path from ``start`` to ``end`` (pixels, y up), 16 ms apart."""
    s = np.linspace(0.0, 1.0, n)
    x = start[0] + (end[0] - start[0]) * s + 15 * np.sin(np.pi * s)
    y = start[1] + (end[1] - start[1]) * s
    return np.column_stack([x, y, t0 + 16.0 * np.arange(n)]).tolist()


FOUR = [stroke((60, 420), (170, 240)), stroke((60, 60), (172, 238)), stroke((580, 420), (470, 240)),
        stroke((580, 60), (468, 242))]
