"""A trained run as the JSON the page draws: the learned field on a grid, goals, grid end points, rollouts.

Everything is in the run's data units (canvas pixels, y up, for a run trained by ``mamp record``). Runs
trained with several seeds are shown by their first seed. The pictures of the :data:`FIELD_CACHE_SIZE`
view boxes asked for last are kept (each costs seconds to compute), and the rollouts are compiled once per
:class:`RunView`.
"""

from __future__ import annotations

import json
import threading
from collections import OrderedDict
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..checkpoint import load_run
from ..data.types import denormalize, normalize
from ..evaluate import saturation_box
from ..methods import build_model
from ..metrics.grid import classify_ends, end_states
from ..metrics.threshold import threshold_value
from ..model import goals_data_units
from ..prepared import prepare_spec
from ..registry import method_spec
from ..rollout import rollout
from ..run_cells import select_cell_dataset
from ..run_metrics import first_run
from ..run_plots import field_on_grid

FIELD_POINTS = 40  # field samples per axis sent to the page (streamlines are integrated there)
MAX_GRID = 50  # grid starts per axis at most (config.grid beyond it would be slow to draw)
MAX_PATH_POINTS = 400  # a hover rollout is thinned to about this many points (its end kept)
METRIC_KEYS = ("rmse", "dtwd", "frechet", "spurious_pct", "goal_distance")
FIELD_CACHE_SIZE = 16  # view boxes whose pictures are kept (one is a few hundred kB)


class LruCache:
    """A mapping that keeps its ``size`` most recently used entries."""

    def __init__(self, size: int):
        self.size = size
        self._items: OrderedDict = OrderedDict()

    def __contains__(self, key) -> bool:
        return key in self._items

    def __len__(self) -> int:
        return len(self._items)

    def get(self, key):
        """The value of ``key`` (now the most recent), or None."""
        if key not in self._items:
            return None
        self._items.move_to_end(key)
        return self._items[key]

    def put(self, key, value) -> None:
        self._items[key] = value
        self._items.move_to_end(key)
        while len(self._items) > self.size:
            self._items.popitem(last=False)


def finite_list(array) -> list:
    """``array.tolist()`` with NaN/inf as ``None`` (JSON has no NaN; a diverged grid start can end there)."""
    array = np.asarray(array, np.float64)
    return np.where(np.isfinite(array), array, None).tolist()


class RunView:
    """A saved run folder (``mamp train``'s), seed 0, ready to be shown.

    Raises:
        ValueError: naming the folder: not a run, or not a 2-D Euclidean model (the page draws a plane).
    """

    def __init__(self, run_dir):
        self.run_dir = Path(run_dir)
        if not self.run_dir.is_dir():
            raise ValueError(f"run {self.run_dir}: no such folder")
        params, config, meta = load_run(self.run_dir)
        dim = int(np.asarray(params.stats.x_min).shape[-1])
        if dim != 2 or config.space != "euclidean" or not method_spec(config.method).demonstrations:
            what = f"dimension {dim}" if dim != 2 else f"space {config.space!r}, method {config.method!r}"
            raise ValueError(f"run {self.run_dir}: the viewer draws 2-D multi-goal runs in the plane; this one has "
                             f"{what}")
        self.config, self.meta = config, meta
        self.model = build_model(config, dim)
        self.params = first_run(jax.tree.map(jnp.asarray, params), 0)
        s = self.params.stats
        self.goals = np.asarray(goals_data_units(s), np.float64)
        self.box = (float(s.x_min[0]), float(s.x_min[1]), float(s.x_max[0]), float(s.x_max[1]))
        if meta.get("data") or not meta.get("specs"):
            self.demos, self.data_note = self._demos(meta.get("data"))
        else:  # a Table 1 cell (table1.py --save-params): run 0 is the first dataset's first seed
            cell = select_cell_dataset(self.run_dir, meta, "0")
            if cell.spec is None:
                self.demos, self.data_note = [], (f"demonstrations not shown (Table 1 cell saved without resolved "
                                                  f"specs: {meta['specs'][0]!r})")
            else:
                self.demos, note = self._demos(cell.spec)
                self.data_note = note or (f"Table 1 cell: dataset {cell.name}, seed {meta.get('seed', 0)}"
                                          if len(meta["specs"]) > 1 else "")
        metrics_path = self.run_dir / "metrics.json"
        self.metrics = {}
        if metrics_path.is_file():
            metrics = json.loads(metrics_path.read_text())
            self.metrics = {k: metrics[k]["per_seed"][0] for k in METRIC_KEYS if k in metrics}
        # Data units; a relative threshold is a share of the run's workspace (mamp_jax.metrics.threshold).
        self.threshold = threshold_value(config, self.params.stats.x_min, self.params.stats.x_max)
        steps = config.grid_steps
        step = self.model.step_normalized
        self._ends = jax.jit(lambda p, z: end_states(lambda x: step(p, x), z, steps, config.grid_batch))
        self._path = jax.jit(lambda p, z: rollout(lambda x: step(p, x), z, steps))
        self._next = jax.jit(jax.vmap(step, in_axes=(None, 0)))  # one step more: trapped or still moving?
        self._cache = LruCache(FIELD_CACHE_SIZE)
        self._lock = threading.Lock()

    def _demos(self, spec) -> tuple[list, str]:
        """The run's demonstrations (data units) for drawing, or none and why."""
        if not spec:
            return [], "config.json names no data"
        try:
            prepared = prepare_spec(spec, self.config)
        except ValueError as err:  # e.g. the demo files were moved: the model can still be shown
            return [], f"demonstrations not shown ({err})"
        return [d[:n].tolist() for d, n in zip(prepared.demos, prepared.lengths)], ""

    def field(self, box: tuple[float, float, float, float] | None = None) -> dict:
        """The page's picture of the run over ``box`` ``(x_min, y_min, x_max, y_max)`` (default: the run's
        workspace box, where the grid below is the evaluation's ``mamp train`` grid):

        ``xs`` ``(n,)``, ``ys`` ``(n,)``, ``u``/``v`` ``(n, n)`` (row = y index) the velocity per step,
        ``goals`` ``(n_goals, 2)``, ``grid`` (starts, ends ``(m, 2)``, nearest goal, spurious, still-moving
        and at-the-workspace-edge flags per start, as in :func:`mamp_jax.metrics.grid.classify_ends`, and
        their percentages), ``demos`` (lists of ``[x, y]``), ``metrics`` (seed 0 of ``metrics.json``).
        """
        box = self.field_box(box)
        with self._lock:  # one computation per box, whoever asks first
            picture = self._cache.get(box)
            if picture is None:
                picture = self._compute_field(box)
                self._cache.put(box, picture)
            return picture

    def field_box(self, box=None) -> tuple[float, float, float, float]:
        """``box`` checked and as floats (default: the run's workspace box)."""
        box = tuple(float(v) for v in (box or self.box))
        if not (len(box) == 4 and all(np.isfinite(box)) and box[2] > box[0] and box[3] > box[1]):
            raise ValueError(f"box {list(box)}: expected x_min, y_min, x_max, y_max with x_max > x_min, y_max > y_min")
        return box

    def has_field(self, box) -> bool:
        """Whether the picture of ``box`` (as :meth:`field_box` returns it) is kept, so costs nothing to send."""
        with self._lock:
            return box in self._cache

    def _compute_field(self, box) -> dict:
        lo, hi = np.array(box[:2]), np.array(box[2:])
        xs, ys, vel = field_on_grid(self.model, self.params, (lo, hi), n=FIELD_POINTS)
        n = min(self.config.grid, MAX_GRID)
        gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], n), np.linspace(lo[1], hi[1], n), indexing="ij")
        starts = jnp.asarray(np.stack([gx.ravel(), gy.ravel()], -1), jnp.float32)
        s = self.params.stats
        ends_norm = self._ends(self.params, normalize(starts, s.x_min, s.x_max))
        ends = denormalize(ends_norm, s.x_min, s.x_max)
        next_ends = denormalize(self._next(self.params, ends_norm), s.x_min, s.x_max)
        grid = jax.device_get(classify_ends(starts, ends, jnp.asarray(self.goals, jnp.float32),
                                            self.threshold, next_ends=next_ends,
                                            box=saturation_box(self.model, s)))
        at_edge = np.zeros(len(starts), bool) if grid.at_edge is None else np.asarray(grid.at_edge)
        run = {"run_dir": str(self.run_dir), "method": self.config.method, "data": self.meta.get("data"),
               "iterations": self.config.iterations, "n_goals": len(self.goals), "threshold": self.threshold,
               "grid_steps": self.config.grid_steps, "status": self.meta.get("status")}
        return {
            "box": list(box), "xs": xs.tolist(), "ys": ys.tolist(),
            "u": finite_list(vel[..., 0]), "v": finite_list(vel[..., 1]),
            "goals": self.goals.tolist(),
            "grid": {"n": n, "starts": np.asarray(grid.starts).tolist(), "ends": finite_list(grid.ends),
                     "goal": np.asarray(grid.nearest_goal).tolist(), "spurious": np.asarray(grid.spurious).tolist(),
                     "still_moving": np.asarray(grid.still_moving).tolist(), "at_edge": at_edge.tolist(),
                     "spurious_pct": float(np.mean(grid.spurious) * 100),
                     "still_moving_pct": float(np.mean(grid.still_moving) * 100),
                     "at_edge_pct": float(np.mean(at_edge) * 100)},
            "demos": self.demos, "data_note": self.data_note, "metrics": self.metrics, "run": run,
        }

    def trajectory(self, x: float, y: float) -> dict:
        """The rollout of the learned policy from ``(x, y)`` (data units) over ``grid_steps`` steps: ``path``
        (about :data:`MAX_PATH_POINTS` of its points, first and last kept), the goal nearest its end, the
        distance to it and whether that is farther than ``threshold`` (spurious)."""
        s = self.params.stats
        z0 = normalize(jnp.asarray([[x, y]], jnp.float32), s.x_min, s.x_max)
        path = np.asarray(denormalize(self._path(self.params, z0)[:, 0], s.x_min, s.x_max), np.float64)
        if not np.isfinite(path).all():
            raise ValueError(f"the rollout from ({x:g}, {y:g}) left the float range")
        stride = max(1, len(path) // MAX_PATH_POINTS)
        shown = path[::stride]
        if len(path) - 1 not in range(0, len(path), stride):
            shown = np.vstack([shown, path[-1:]])
        distances = np.linalg.norm(self.goals - path[-1], axis=1)
        goal = int(np.argmin(distances))
        return {"start": [x, y], "path": shown.tolist(), "end": path[-1].tolist(), "steps": len(path) - 1,
                "goal": goal, "distance": float(distances[goal]),
                "spurious": bool(distances[goal] > self.threshold)}
