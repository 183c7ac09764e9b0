"""Progress on stderr: a bar on a terminal, start and end lines elsewhere, nothing when quiet."""

import io

import numpy as np
import pytest

from axial_jax import progress


class Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.fixture(autouse=True)
def no_delay(monkeypatch):
    monkeypatch.setattr(progress, "DELAY_S", 0.0)


def test_work_refused_before_the_delay_shows_nothing(monkeypatch):
    monkeypatch.setattr(progress, "DELAY_S", 5.0)
    for file in (io.StringIO(), Terminal()):
        with pytest.raises(ValueError):
            with progress.Progress("twin", 1, "puncture", file=file) as bar:
                bar.phase("compiling")
                raise ValueError("bad input")
        assert file.getvalue() == ""


def test_a_log_gets_a_start_line_its_phases_and_the_final_state():
    log = io.StringIO()
    bar = progress.Progress("identify", 100, "iteration", file=log)
    bar.phase("compiling")
    bar.running()
    for _ in range(7):
        bar.update(1, "best J 0.12")
    bar.close("stall at 7/100")
    lines = log.getvalue().splitlines()
    assert lines[:2] == ["identify: 100 iterations to run", "identify: compiling"]
    assert lines[2].startswith("identify: stall at 7/100 (7/100 iterations, ") and len(lines) == 3
    assert "\r" not in log.getvalue()


def test_a_terminal_bar_shows_the_phase_and_an_early_stop_reads_as_finished():
    tty = Terminal()
    bar = progress.Progress("identify", 100, "it", file=tty)
    bar.phase("compiling")
    bar._bar.refresh()  # what the clock's tick draws
    assert "compiling" in tty.getvalue() and "0/100" in tty.getvalue()
    bar.running()
    for _ in range(7):
        bar.update(1)
    bar.close("converged at 7/100")
    last = tty.getvalue().split("\r")[-1]
    assert "100%" in last and "7/7" in last and "converged at 7/100" in last


def test_quiet_writes_nothing_and_an_error_closes_the_bar():
    log = io.StringIO()
    with progress.Progress("velocity", 3, "sweep", enabled=False, file=log) as bar:
        bar.phase("compiling")
        bar.update(1)
    assert log.getvalue() == ""
    with pytest.raises(KeyboardInterrupt):
        with progress.Progress("velocity", 3, "sweep", file=log):
            raise KeyboardInterrupt
    assert log.getvalue().splitlines()[-1].startswith("velocity: interrupted (0/3 sweeps")


def test_counting_advances_one_batch_per_traces_call_and_passes_the_rest_through():
    class Engine:
        name = "fake"

        def traces(self, params, signals, controller=None):
            return type("Trace", (), {"x_mm": np.zeros((4, 10))})()

    log = io.StringIO()
    bar = progress.Progress("velocity", 2, "sweep", file=log)
    engine = progress.Counting(Engine(), bar)
    engine.traces(None, None, controller="c")
    engine.traces(None, None)
    bar.close("done")
    assert engine.name == "fake" and bar.n == 2
    assert log.getvalue().splitlines()[-1].startswith("velocity: done (2/2 sweeps")


def test_a_log_tells_the_count_and_the_time_left_while_the_work_advances(monkeypatch):
    monkeypatch.setattr(progress, "LINE_EVERY_S", 0.0)
    log = io.StringIO()
    bar = progress.Progress("identify", 10, "iteration", file=log)
    bar.running()
    bar.update(1, "best J 0.5")
    bar.close("stall at 1/10")
    line = log.getvalue().splitlines()[1]
    assert line.startswith("identify: 1/10 iterations, ") and " s left; best J 0.5" in line
