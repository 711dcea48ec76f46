"""Progress that tells the truth: `mamp train` in a real terminal (a pty of 80 columns) shows every phase,
keeps updating while XLA compiles and while chunks run, and never draws a line wider than the terminal;
piped, it prints one plain line per phase."""

import fcntl
import os
import pty
import re
import select
import struct
import subprocess
import sys
import termios
import time

import pytest

from mamp_jax.progress import Reporter, clock, loss_text

ANSI = re.compile(r"\x1b\[[0-9;]*[A-Za-z]")
TINY = ["--preset", "tiny", "--data", "synthetic:two_goals?n_points=60", "--set", "grid=8", "grid_steps=20"]


def _mamp(args):
    return [sys.executable, "-c", "import sys; sys.argv[0] = 'mamp'; from mamp_jax.cli import run; run()", *args]


def _in_a_terminal(argv, columns=80, timeout=300):
    """Runs ``argv`` with stdout and stderr on a pty of ``columns`` columns: ``[(seconds, text), ...]``."""
    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, columns, 0, 0))
    env = dict(os.environ, COLUMNS=str(columns), TERM="xterm")
    proc = subprocess.Popen(argv, stdin=slave, stdout=slave, stderr=slave, env=env, close_fds=True)
    os.close(slave)
    out, start = [], time.monotonic()
    try:
        while time.monotonic() - start < timeout:
            ready, _, _ = select.select([master], [], [], 0.1)
            if ready:
                try:
                    data = os.read(master, 65536)
                except OSError:  # the child closed the terminal
                    break
                if not data:
                    break
                out.append((time.monotonic() - start, data.decode(errors="replace")))
            elif proc.poll() is not None:
                break
    finally:
        proc.kill() if proc.poll() is None else None
        os.close(master)
    assert proc.wait() == 0, "".join(text for _, text in out)[-2000:]
    return out


def _screens(chunks):
    """Every line the terminal showed, as drawn (escape codes removed), with the time it was written."""
    for t, text in chunks:
        for piece in re.split(r"[\r\n]+", text):
            piece = ANSI.sub("", piece)
            if piece.strip():
                yield t, piece


def test_training_in_a_terminal_fits_80_columns_and_updates_during_compile_and_training(tmp_path):
    chunks = _in_a_terminal(_mamp(["train", *TINY, "--out", str(tmp_path / "run")]))
    screens = list(_screens(chunks))
    too_wide = [line for _, line in screens if len(line) > 80 and str(tmp_path) not in line]  # paths are the user's
    assert not too_wide, too_wide[:3]
    compiling = [(t, line) for t, line in screens if "compiling the training chunk" in line]
    assert len({line for _, line in compiling}) >= 2, "the clock must move while XLA compiles"
    training = [line for _, line in screens if re.search(r"\d+/200 it", line)]
    assert any(re.search(r"\b(50|100|150)/200 it", line) for line in training), training[:5]
    assert any(re.search(r"ETA \d+:\d\d\s+[\d.]+ it/s", line) for line in training)
    losses = [line for _, line in screens if line.startswith("  loss ")]
    assert losses and not any("weight" in line for line in losses)  # the schedule is not a loss
    seen = " ".join(line for _, line in screens)
    for phase in ("starting: loading JAX", "saving the parameters", "evaluating: the 8 x 8 grid, 20 steps",
                  "checking the latent attractors", "drawing the plots", "writing", "trained 200 iterations in"):
        assert phase in seen, phase
    # the clock keeps moving while the slow phases run (redrawn by the ticker, not only at phase changes)
    for phase in ("starting: loading JAX", "evaluating: the 8 x 8 grid"):
        assert len({line for _, line in screens if line.startswith(phase)}) >= 2, phase
    table = [line for _, line in screens if line.startswith("  ") and not line.startswith("  loss ")]
    assert any(line.startswith("  spurious grid starts") for line in table)


@pytest.mark.slow  # two trainings in processes of their own; the plain mode is unit-tested below
def test_piped_output_is_one_plain_line_per_phase(tmp_path):
    proc = subprocess.run(_mamp(["train", *TINY, "--out", str(tmp_path / "run")]), capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.splitlines()
    assert "\r" not in proc.stderr and "\x1b" not in proc.stderr
    phases = [line for line in lines if line.endswith("...")]
    assert phases[:3] == ["starting: loading JAX...", "loading synthetic:two_goals?n_points=60...",
                          "compiling the training chunk..."]
    assert len(phases) == len(set(phases))  # each phase once
    assert any(re.fullmatch(r"trained 200 iterations in 0:\d\d \([\d.]+ it/s, compiling included\)", line)
               for line in lines)
    quiet = subprocess.run(_mamp(["train", *TINY, "--out", str(tmp_path / "quiet"), "--quiet"]), capture_output=True,
                           text=True, timeout=300)
    assert quiet.returncode == 0 and quiet.stderr == "", quiet.stderr
    assert "spurious grid starts" in quiet.stdout


def test_eta_comes_from_measured_chunks_without_the_compile_time(monkeypatch):
    now = [100.0]
    monkeypatch.setattr(time, "perf_counter", lambda: now[0])
    rep = Reporter(None, live=False, width=80)
    rep.start_training("m", 1000)
    rep.compiling()
    now[0] += 30.0  # a long compile
    rep.running()
    now[0] += 2.0
    rep.chunk_done(100, {"loss": 0.5, "mapping_weight": 0.9})
    # 100 iterations in 2 s of running: 900 left take 18 s, whatever the 30 s compile was
    (head, losses) = rep.lines(now[0])
    assert "100/1000 it  10%" in head and "ETA 0:18" in head and "50 it/s" in head
    assert losses == "  loss 0.5"
    rep.running()
    now[0] += 1.0  # a second into the next chunk: the ETA counts down
    assert "ETA 0:17" in rep.lines(now[0])[0] and "100/1000 it" in rep.lines(now[0])[0]


def test_lines_are_cut_to_the_width_and_losses_abbreviated():
    losses = {"loss": 1.234e-3, "imitation": 2.5e-4, "stability": 3.1e-5, "mapping": 1e-2, "orientation": 4.4e-3,
              "mapping_weight": 0.5}
    assert "weight" not in loss_text(losses, 200) and loss_text(losses, 200).startswith("  loss 0.00123")
    short = loss_text(losses, 50)
    assert len(short) <= 50 and "imit" in short
    rep = Reporter(None, width=40)
    rep.phase("evaluating: the 100 x 100 grid, 2000 steps, of a very long run name")
    assert all(len(line) <= 40 for line in rep.lines())
    assert clock(3725) == "1:02:05" and clock(65.4) == "1:05"


@pytest.mark.parametrize("stream_is_terminal", [True, False])
def test_a_reporter_on_a_stream_that_is_not_a_terminal_never_redraws(stream_is_terminal, tmp_path):
    class Stream:
        def __init__(self):
            self.text = ""

        def write(self, s):
            self.text += s

        def flush(self):
            pass

        def isatty(self):
            return stream_is_terminal

    stream = Stream()
    with Reporter(stream, tick=0.05) as rep:
        rep.phase("evaluating")
        time.sleep(0.3)
    if stream_is_terminal:
        assert stream.text.count("\r\x1b[2K") >= 3  # redrawn while the phase went on
    else:
        assert stream.text == "evaluating...\n"
