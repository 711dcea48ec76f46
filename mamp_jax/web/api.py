"""The page's JSON endpoints, independent of HTTP: ``App.get(path, query)`` and ``App.post(path, body)`` return
``(status, object)``; :mod:`~mamp_jax.web.server` puts them on the wire (and checks who is asking).

Endpoints (bodies and answers are JSON; an error answer is ``{"error": message}`` with a 4xx status):

- ``GET /api/info``: mode (``record`` or ``view``), folders, canvas size, methods, presets, the saved strokes;
- ``POST /api/demos`` ``{"strokes": [[[x, y, t_ms], ...], ...], "canvas": {"width": W, "height": H}}``:
  validates and saves every stroke (canvas pixels, y up; see :mod:`~mamp_jax.web.demos`), the previous
  recording's files moved into a ``DIR/backup-...`` folder first;
- ``POST /api/train`` ``{"method", "goals", "preset", "iterations", "set"}``: checks the request against
  :data:`TRAIN_LIMITS` and the saved demos against the config, then trains in a background thread
  (``mamp_jax.pipeline.train_job``) into a fresh ``DIR/run.training-...`` folder that becomes ``DIR/run``
  once it is complete, the previous ``DIR/run`` renamed ``DIR/run.previous-...``;
- ``GET /api/status``: ``state`` (idle, training, evaluating, complete, failed), iterations ``done`` / ``total``,
  ``message``, ``error``, the equivalent ``mamp train`` command;
- ``GET /api/field?box=x0,y0,x1,y1``: the learned field, goals and grid ends (:meth:`RunView.field`); a box
  not computed yet costs seconds of CPU, so at most :data:`FIELD_BURST` of them at once, refilled one per
  :data:`FIELD_REFILL_S` seconds (else 429 with ``retry_after``);
- ``POST /api/trajectory`` ``{"x", "y"}``: the rollout from a point, data units (:meth:`RunView.trajectory`).

The checks of each request (its limits, the field rate, :class:`ApiError`) are :mod:`~mamp_jax.web.checks`.
"""

from __future__ import annotations

import json
import math
import os
import shlex
import threading
import time
import traceback
from pathlib import Path

from ..config import PRESETS, parse_overrides, preset
from ..registry import method_names
from .checks import FIELD_BURST, FIELD_REFILL_S, TRAIN_LIMITS, ApiError, TokenBucket, _integer, _number
from .checks import MAX_ACTIVATIONS as MAX_ACTIVATIONS
from .checks import limits_problem as limits_problem
from .checks import parse_box as parse_box
from .demos import (
    UNITS,
    check_canvas,
    clean_strokes,
    demo_spec,
    fresh_path,
    load_recording,
    save_recording,
    stroke_label,
    strokes_json,
)

DEFAULT_CANVAS = (640, 480)
# Methods offered in the page: every one that learns a 2-D field from demonstrations ending at goals
# ("continuous" learns a contour of goals and is left out).
PAGE_METHODS = method_names(demonstrations=True)
# The spurious threshold is 2 % of the canvas workspace by default (mamp_jax.metrics.threshold), so pixels
# need no special value. Hand-drawn demos of one goal end a few pixels apart, so each is bent onto its goal
# (end_at_goal). Shown, and editable, in the page.
DEFAULT_SET = "end_at_goal=true"
RUN_SUBDIR = "run"


class App:
    """The state behind one page: a recorder (``mode="record"``, demos in ``out_dir``, runs in
    ``out_dir/run``) or a viewer of ``run_dir`` (``mode="view"``, loaded at once so a bad folder fails
    before the server starts)."""

    def __init__(self, mode: str, *, out_dir=None, run_dir=None, canvas: tuple[int, int] | None = None):
        if mode not in ("record", "view"):
            raise ValueError(f"mode {mode!r}: expected 'record' or 'view'")
        self.mode = mode
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._view = None
        self.field_budget = TokenBucket(FIELD_BURST, FIELD_REFILL_S)
        self.status = {"state": "idle", "done": 0, "total": 0, "message": "", "error": None, "command": None,
                       "seconds": 0.0}
        if mode == "view":
            from .view import RunView

            self.out_dir, self.run_dir = None, Path(run_dir)
            self._view = RunView(self.run_dir)
            self.canvas = canvas or DEFAULT_CANVAS
            self.strokes = []
            return
        self.out_dir = Path(out_dir)
        if self.out_dir.exists() and not self.out_dir.is_dir():
            raise ValueError(f"--out {self.out_dir}: exists and is not a folder")
        self.run_dir = self.out_dir / RUN_SUBDIR
        self.strokes, saved_canvas = load_recording(self.out_dir)  # go on with an earlier recording
        self.canvas = canvas or saved_canvas or DEFAULT_CANVAS
        check_canvas({"width": self.canvas[0], "height": self.canvas[1]})
        if self._run_complete():
            self.status.update(state="complete", message=f"the last training in {self.run_dir}")

    # -- dispatch ---------------------------------------------------------------------------------------

    def get(self, path: str, query: dict[str, str]) -> tuple[int, dict]:
        routes = {"/api/info": self.info, "/api/status": self.get_status, "/api/field": lambda: self.field(query)}
        return self._call(routes, path)

    def post(self, path: str, body: bytes) -> tuple[int, dict]:
        try:
            payload = json.loads(body or b"{}")
        except ValueError as err:  # not JSON, not UTF-8, or a number of more digits than Python converts
            return 400, {"error": f"request body is not valid JSON ({err})"}
        except RecursionError:  # the server refuses such bodies first; a direct caller may not
            return 400, {"error": "request body: JSON nested too deeply"}
        if not isinstance(payload, dict):
            return 400, {"error": "request body: expected a JSON object"}
        routes = {"/api/demos": lambda: self.save_demos(payload), "/api/train": lambda: self.train(payload),
                  "/api/trajectory": lambda: self.trajectory(payload)}
        return self._call(routes, path)

    def _call(self, routes, path) -> tuple[int, dict]:
        if path not in routes:
            return 404, {"error": f"no endpoint {path}"}
        try:
            return 200, routes[path]()
        except ApiError as err:
            answer = {"error": str(err)}
            if err.retry_after is not None:
                answer["retry_after"] = err.retry_after
            return err.status, answer
        except ValueError as err:  # the library's messages name the input and the problem
            return 400, {"error": str(err)}

    # -- endpoints --------------------------------------------------------------------------------------

    def info(self) -> dict:
        return {
            "mode": self.mode, "out_dir": str(self.out_dir) if self.out_dir else None, "run_dir": str(self.run_dir),
            "canvas": {"width": self.canvas[0], "height": self.canvas[1]}, "units": UNITS,
            "methods": list(PAGE_METHODS), "presets": list(PRESETS),
            "defaults": {"method": "multi_condor", "preset": "quick", "goals": 2, "iterations": None,
                         "set": DEFAULT_SET},
            "strokes": strokes_json(self.strokes), "has_run": self._view is not None or self._run_complete(),
            "status": self.get_status(),
        }

    def get_status(self) -> dict:
        with self._lock:
            return dict(self.status)

    def save_demos(self, payload: dict) -> dict:
        self._recorder_only("save demonstrations")
        canvas = check_canvas(payload.get("canvas", {"width": self.canvas[0], "height": self.canvas[1]}))
        strokes = clean_strokes(payload.get("strokes"))
        with self._lock:
            if self.status["state"] in ("training", "evaluating"):
                raise ApiError(409, "training in progress: wait until it has finished, then save")
            paths, backup = save_recording(self.out_dir, strokes, canvas)
            self.strokes, self.canvas = strokes, canvas
        dropped = sum(len(raw) for raw in payload["strokes"]) - sum(len(s.points) for s in strokes)
        return {"saved": len(paths), "files": [p.name for p in paths], "points": [len(s.points) for s in strokes],
                "repeats_dropped": dropped, "out_dir": str(self.out_dir), "data": demo_spec(self.out_dir),
                "backup": str(backup) if backup else None}

    def train(self, payload: dict) -> dict:
        self._recorder_only("train")
        config, command = self._train_config(payload)
        spec = demo_spec(self.out_dir)
        with self._lock:
            if self.status["state"] in ("training", "evaluating"):
                raise ApiError(409, "training in progress: wait until it has finished")
            if self.run_dir.exists() and not (self.run_dir / "config.json").is_file():
                raise ApiError(409, f"{self.run_dir} exists and is not a run folder: move it away to train here")
            self._view = None
            staging = fresh_path(self.out_dir, f"{RUN_SUBDIR}.training")
            self.status = {"state": "training", "done": 0, "total": config.iterations, "error": None,
                           "message": "compiling the training step", "command": command, "seconds": 0.0,
                           "run_dir": str(self.run_dir)}
            self._thread = threading.Thread(target=self._train_thread, args=(config, spec, staging), daemon=True,
                                            name="mamp-train")
            self._thread.start()
        return self.get_status()

    def field(self, query: dict[str, str]) -> dict:
        view = self._current_view()
        box = view.field_box(parse_box(query.get("box")))
        if not view.has_field(box):
            wait = self.field_budget.take()
            if wait:
                seconds = math.ceil(wait)
                raise ApiError(429, f"box {query.get('box')!r}: too many new field pictures asked for; try again "
                                    f"in {seconds} s", retry_after=seconds)
        return view.field(box)

    def trajectory(self, payload: dict) -> dict:
        return self._current_view().trajectory(_number(payload, "x"), _number(payload, "y"))

    # -- helpers ----------------------------------------------------------------------------------------

    def _recorder_only(self, what: str) -> None:
        if self.mode != "record":
            raise ApiError(403, f"viewer mode (run {self.run_dir}): cannot {what} here; use 'mamp record --out DIR'")

    def _run_complete(self) -> bool:
        try:
            return json.loads((self.run_dir / "config.json").read_text()).get("status") == "complete"
        except (OSError, ValueError, AttributeError):
            return False

    def _current_view(self):
        with self._lock:
            if self._view is None:
                if self.status["state"] in ("training", "evaluating"):
                    raise ApiError(409, "training in progress: the field is shown when it has finished")
                if not self._run_complete():
                    raise ApiError(404, "no trained model yet: draw demonstrations, then press Train")
                from .view import RunView

                self._view = RunView(self.run_dir)
            return self._view

    def _train_config(self, payload: dict):
        """The config and the equivalent ``mamp train`` command of a train request, after the checks that
        give the page a clear message before any thread starts."""
        method = payload.get("method") or "multi_condor"
        if method not in PAGE_METHODS:
            raise ApiError(400, f"method {method!r}: expected one of {', '.join(PAGE_METHODS)}")
        size = payload.get("preset") or "quick"
        if size not in PRESETS:
            raise ApiError(400, f"preset {size!r}: expected one of {', '.join(PRESETS)}")
        goals = _integer(payload.get("goals", 2), "goals", TRAIN_LIMITS["n_goals"])
        iterations = payload.get("iterations")
        iterations = None if iterations in (None, "") else _integer(iterations, "iterations",
                                                                    TRAIN_LIMITS["iterations"])
        extra = payload.get("set") or ""
        items = shlex.split(extra) if isinstance(extra, str) else extra
        if not (isinstance(items, list) and all(isinstance(i, str) for i in items)):
            raise ApiError(400, "set: expected 'key=value key=value ...'")
        overrides = parse_overrides(items)
        overrides["n_goals"] = goals
        if iterations is not None:
            overrides["iterations"] = iterations
        config = preset(size, method).replace(**overrides)
        problem = limits_problem(config)
        if problem:
            raise ApiError(400, problem)

        strokes, _ = load_recording(self.out_dir)
        if not strokes:
            raise ApiError(400, "nothing drawn: draw at least one demonstration per goal and save, then Train")
        if goals > len(strokes):
            raise ApiError(400, f"{goals} goals but only {len(strokes)} demonstration{'s' * (len(strokes) != 1)}: "
                                "draw at least one demonstration per goal, or lower Goals")
        if not config.resample:
            for i, stroke in enumerate(strokes):
                if len(stroke.points) < config.window:
                    raise ApiError(400, f"{stroke_label(i)} has {len(stroke.points)} points, fewer than the training "
                                        f"window (window={config.window}): draw it longer or slower, or lower the "
                                        "window (--set window=N)")
        from ..prepared import prepare_spec

        prepare_spec(demo_spec(self.out_dir), config)  # e.g. more goals than distinct end points
        command = ["mamp", "train", "--method", method, "--data", demo_spec(self.out_dir), "--preset", size,
                   "--goals", str(goals)]
        if iterations is not None:
            command += ["--iterations", str(iterations)]
        command += ["--out", str(self.run_dir)]
        if items:
            command += ["--set", *items]
        return config, shlex.join(command)

    def _update(self, **changes) -> None:
        with self._lock:
            self.status.update(changes)

    def _swap_in(self, staging: Path) -> Path | None:
        """``staging`` becomes ``run_dir``; the previous ``run_dir`` is renamed ``run.previous-...`` (returned)."""
        with self._lock:
            backup = None
            if self.run_dir.exists():
                backup = fresh_path(self.out_dir, f"{RUN_SUBDIR}.previous")
                os.rename(self.run_dir, backup)
            os.rename(staging, self.run_dir)
            return backup

    def _keep_failed(self, staging: Path) -> str:
        """A failed training's folder (if it wrote one) renamed ``run.failed-...``; where it is, for the page."""
        if not staging.exists():
            return ""
        with self._lock:
            failed = fresh_path(self.out_dir, f"{RUN_SUBDIR}.failed")
            os.rename(staging, failed)
        return f" (its folder: {failed})"

    def _train_thread(self, config, spec: str, staging: Path) -> None:
        from ..pipeline import train_job
        from ..training import NumericalFault
        from .view import RunView

        start = time.perf_counter()

        def on_progress(done: int, total: int) -> None:
            self._update(done=done, total=total, seconds=time.perf_counter() - start,
                         state="training" if done < total else "evaluating",
                         message=f"{done} / {total} iterations" if done < total else "evaluating the model")

        try:
            # Trained beside the previous run, which stays DIR/run until this one is complete.
            metrics = train_job(config, spec, staging, progress=False, on_progress=on_progress)
            self._update(state="evaluating", message="drawing the field")
            backup = self._swap_in(staging)
            view = RunView(self.run_dir)
            view.field((0.0, 0.0, float(self.canvas[0]), float(self.canvas[1])))  # what the page asks for next
            summary = {k: metrics[k]["mean"] for k in ("rmse", "spurious_pct", "goal_distance") if k in metrics}
            kept = f"; the previous run is kept in {backup}" if backup else ""
            with self._lock:
                self._view = view
                self.status.update(state="complete", seconds=time.perf_counter() - start, metrics=summary,
                                   message=f"trained in {time.perf_counter() - start:.0f} s{kept}",
                                   backup=str(backup) if backup else None)
        except (ValueError, NumericalFault) as err:
            self._update(state="failed", error=str(err) + self._keep_failed(staging), message="training failed",
                         seconds=time.perf_counter() - start)
        except Exception as err:  # keep the server up, and say what happened
            traceback.print_exc()
            self._update(state="failed", error=f"internal error: {type(err).__name__}: {err}"
                                               f"{self._keep_failed(staging)}",
                         message="training failed", seconds=time.perf_counter() - start)

    def wait(self, timeout: float | None = None) -> dict:
        """Waits for the training thread (tests, scripts) and returns the status."""
        thread = self._thread
        if thread is not None:
            thread.join(timeout)
        return self.get_status()
