"""What a job shows while it runs: the phase it is in (compiling, training, evaluating, plotting, writing),
how far training is, and an ETA from measured chunk times.

On a terminal a :class:`Reporter` redraws two lines at least every second (the clock keeps moving while XLA
compiles or a chunk runs), cut to the terminal's width; elsewhere (a log file, CI) it prints one line per
phase. Iteration counts are those of finished chunks only, never interpolated; the ETA is the remaining
iterations at the rate measured over the finished chunks, compile time excluded.
"""

from __future__ import annotations

import shutil
import sys
import threading
import time
from typing import TextIO

# Logged entries that are schedules (a loss weight that decays), not losses: never shown as losses.
_SCHEDULE_SUFFIX = "_weight"
_ABBREVIATIONS = {"imitation": "imit", "stability": "stab", "mapping": "map", "orientation": "orient",
                  "boundary": "bound", "triplet": "trip", "negatives": "neg"}


def clock(seconds: float) -> str:
    """``m:ss`` (or ``h:mm:ss``) of a duration."""
    seconds = max(0, int(round(seconds)))
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


def loss_text(losses: dict[str, float], width: int) -> str:
    """The losses as ``name value`` pairs, schedules left out, abbreviated and cut to ``width`` columns."""
    items = [(k, v) for k, v in losses.items() if not k.endswith(_SCHEDULE_SUFFIX)]
    items.sort(key=lambda kv: kv[0] != "loss")  # the total first
    for names in (lambda k: k, lambda k: _ABBREVIATIONS.get(k, k)):
        text = "  " + "  ".join(f"{names(k)} {v:.3g}" for k, v in items)
        if len(text) <= width:
            return text
    return text[:max(width - 1, 0)] + "…"


class Reporter:
    """Progress of one job on ``stream`` (``None``: silent). ``live``: redraw in place (default: when the
    stream is a terminal); ``width``: columns (default: the terminal's); ``tick``: seconds between redraws.

    The job calls :meth:`phase` as it moves on, :meth:`start_training` / :meth:`compiling` /
    :meth:`running` / :meth:`chunk_done` / :meth:`end_training` around its chunks, and :meth:`close` at
    the end (also on errors)."""

    def __init__(self, stream: TextIO | None = sys.stderr, *, live: bool | None = None, width: int | None = None,
                 tick: float = 0.5):
        self.stream = stream
        self.live = bool(stream is not None and (live if live is not None else _is_terminal(stream)))
        self._width = width
        self._tick = tick
        self._lock = threading.Lock()
        self._drawn = 0  # lines of the last live draw
        self._phase, self._phase_start = None, time.perf_counter()
        self._train: dict | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ the job's calls
    def phase(self, text: str) -> None:
        """A new phase (``"evaluating the 40 x 40 grid"``); the clock restarts."""
        with self._lock:
            self._phase, self._phase_start = text, time.perf_counter()
            self._train = None if not text.startswith(("compiling", "training")) else self._train
        if not self.live:
            self._line(f"{text}...")
        self._ensure_ticking()
        self._draw()

    def start_training(self, desc: str, total: int, done: int = 0) -> None:
        """Training of ``total`` iterations begins (``done`` of them already, when resuming)."""
        with self._lock:
            self._train = {"desc": desc, "total": total, "done": done, "start_done": done, "losses": {},
                           "run_seconds": 0.0, "run_iters": 0, "chunk_start": None, "last_update": None,
                           "start": time.perf_counter()}
        if not self.live:
            self._line(f"{desc}: training {total - done} iterations" + (f" (from {done})" if done else ""))

    def compiling(self, what: str = "the training chunk") -> None:
        """XLA compiles a program (the first chunk, or a chunk of another length or precision)."""
        self.phase(f"compiling {what}")

    def running(self) -> None:
        """A chunk runs (its program is compiled)."""
        with self._lock:
            if self._train is not None:
                self._train["chunk_start"] = time.perf_counter()
            label = "training"
            changed = self._phase != label
            self._phase = label
            if changed:
                self._phase_start = time.perf_counter()
        self._draw()

    def chunk_done(self, done: int, losses: dict[str, float]) -> None:
        """A chunk finished: ``done`` iterations in all, the losses at its last iteration."""
        now = time.perf_counter()
        with self._lock:
            t = self._train
            if t is None:
                return
            if t["chunk_start"] is not None:
                t["run_seconds"] += now - t["chunk_start"]
                t["run_iters"] += done - t["done"]
            t["done"], t["losses"], t["chunk_start"], t["last_update"] = done, dict(losses), None, now
        self._draw()

    def end_training(self, seconds: float) -> None:
        """Training finished after ``seconds`` (compiling included)."""
        with self._lock:
            t = self._train
        if t is not None:
            trained = t["done"] - t["start_done"]
            self.note(f"trained {trained} iterations in {clock(seconds)} "
                      f"({trained / max(seconds, 1e-9):.1f} it/s, compiling included)", always=False)
        with self._lock:
            self._train, self._phase = None, None

    def note(self, text: str, always: bool = True) -> None:
        """A line that stays (printed above the live lines). ``always``: a finding the user must see (a data
        note, a warning), which a silent reporter prints on stderr too; else progress, which it drops."""
        if self.stream is None:
            if always:
                print(text, file=sys.stderr, flush=True)
            return
        with self._lock:
            self._clear()
            self.stream.write(text + "\n")
            self.stream.flush()
        self._draw()

    def close(self) -> None:
        """Stops redrawing and leaves the last state on screen."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self.live and self.stream is not None:
            with self._lock:
                self._clear()
                self.stream.flush()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # ------------------------------------------------------------------ drawing
    def lines(self, now: float | None = None) -> list[str]:
        """What the live display shows now: one or two lines, each at most the width."""
        now = time.perf_counter() if now is None else now
        width = self.width()
        with self._lock:
            phase, since, t = self._phase, self._phase_start, (dict(self._train) if self._train else None)
        if t is None:
            return [_fit(f"{phase} {clock(now - since)}", width)] if phase else []
        total, done = t["total"], t["done"]
        if phase and phase.startswith("compiling"):
            where = f"  (at {done}/{total} it)" if done > t["start_done"] else ""
            return [_fit(f"{t['desc']}: {phase} {clock(now - since)}{where}", width)]
        pct = 100.0 * done / max(total, 1)
        elapsed = now - t["start"]
        head = f"{done}/{total} it {pct:3.0f}%  {clock(elapsed)}"
        running = t["run_seconds"] + (now - t["chunk_start"] if t["chunk_start"] is not None else 0.0)
        if t["run_iters"] > 0:
            rate = t["run_iters"] / t["run_seconds"]
            left = max((total - done) / rate - (running - t["run_seconds"]), 0.0)
            head += f"  ETA {clock(left)}  {rate:.3g} it/s"
        else:
            head += "  ETA after the first chunk"
        first = f"{t['desc']}  {head}"
        out = [_fit(first if len(first) <= width else head, width)]
        if t["losses"]:
            out.append(loss_text(t["losses"], width))
        return out

    def width(self) -> int:
        if self._width is not None:
            return self._width
        return max(shutil.get_terminal_size((80, 24)).columns, 20)

    def _draw(self) -> None:
        if not self.live:
            return
        lines = self.lines()
        with self._lock:
            self._clear()
            self.stream.write("\n".join(lines))
            self.stream.flush()
            self._drawn = len(lines)

    def _clear(self) -> None:
        """Erases the last live draw (the caller holds the lock)."""
        if self.live and self._drawn:
            self.stream.write("\r\x1b[2K" + "\x1b[1A\x1b[2K" * (self._drawn - 1))
            self._drawn = 0

    def _line(self, text: str) -> None:
        if self.stream is not None:
            self.stream.write(text + "\n")
            self.stream.flush()

    def _ensure_ticking(self) -> None:
        if not self.live or self._thread is not None:
            return

        def tick():
            while not self._stop.wait(self._tick):
                self._draw()

        self._thread = threading.Thread(target=tick, name="mamp-progress", daemon=True)
        self._thread.start()


def _fit(text: str, width: int) -> str:
    return text if len(text) <= width else text[:max(width - 1, 0)] + "…"


def _is_terminal(stream) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


def as_reporter(progress) -> Reporter:
    """``progress`` as a :class:`Reporter`: itself, one on stderr for ``True``, a silent one for ``False``."""
    if isinstance(progress, Reporter):
        return progress
    return Reporter(sys.stderr if progress else None)


__all__ = ["Reporter", "as_reporter", "clock", "loss_text"]

