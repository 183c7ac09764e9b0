"""Progress of long work on stderr: a phase ("compiling"), a total and the state it ended in.

On a terminal a tqdm bar redraws in place, its clock ticking even while one long
batch or compile runs. Anywhere else (a redirected log, a notebook, a test) it
writes a line when the work starts, one per phase, one every ``LINE_EVERY_S`` while
it advances (the count and the time left) and one when it ends, so a log holds no
``\r`` updates. Nothing shows before the work has run for ``DELAY_S``:
input refused at once stays a one-line error. Plain ``tqdm.tqdm``: ``tqdm.auto``
warns in a notebook without ipywidgets. Each step that advances is also where a
command line's SIGINT takes effect that a library's exception handler swallowed
(:func:`axial_jax.interrupt.check`): a run never searches on past it.
"""

import sys
import threading
import time

from tqdm import tqdm

from axial_jax import interrupt

TICK_S = 1.0
"""How often a terminal bar redraws while nothing advances it (its elapsed time keeps moving)."""

DELAY_S = 0.5
"""Work that ends (or fails) sooner shows no progress at all."""

LINE_EVERY_S = 10.0
"""Outside a terminal, how often a line tells the count and the time left while the work advances."""


class Progress:
    """``total`` steps of ``unit`` under ``desc``; nothing at all when ``enabled`` is false.

    ``phase(text)`` says what runs now (e.g. "compiling"), ``running()`` restarts the
    clock after a compile (so the rate and time left are the steps'), ``update(n, text)``
    advances, and ``close(state)`` ends with why the work stopped ("stall at 7/100"). As a
    context manager, work that raises closes the bar with "interrupted".
    """

    def __init__(self, desc: str, total: int, unit: str = "it", enabled: bool = True, file=None):
        self.desc, self.total, self.unit, self.n = desc, int(total), unit, 0
        self.enabled = bool(enabled)
        self._file = file or sys.stderr
        self._start = self._run_start = self._last_line = time.perf_counter()
        self._run_n = 0
        self._bar, self._closed = None, False
        if not self.enabled:
            return
        self._stop = threading.Event()
        if getattr(self._file, "isatty", lambda: False)():
            self._bar = tqdm(total=self.total, desc=desc, unit=unit, file=self._file, dynamic_ncols=True,
                             delay=DELAY_S)
            threading.Thread(target=self._tick, daemon=True).start()
        else:
            self._lock = threading.Lock()
            self._pending, self._shown = [f"{_count(self.total, unit)} to run"], False
            self._timer = threading.Timer(DELAY_S, self._show)
            self._timer.daemon = True
            if DELAY_S > 0:
                self._timer.start()
            else:
                self._show()

    def _tick(self):
        while not self._stop.wait(TICK_S):
            self._bar.refresh()

    def _show(self):
        """The work outlasted the delay: write the lines held back so far."""
        with self._lock:
            if not self._closed:
                self._shown = True
                for text in self._pending:
                    self._write(text)

    def _write(self, text):
        print(f"{self.desc}: {text}", file=self._file, flush=True)

    def _line(self, text):
        with self._lock:
            if self._shown:
                self._write(text)
            else:
                self._pending.append(text)

    def phase(self, text: str):
        """What runs now: beside the bar, or a line of its own."""
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=False)
        elif self.enabled:
            self._line(text)

    def running(self, text: str = ""):
        """The compile is over: restart the clock, so the rate and the time left are the steps'."""
        self._run_start, self._run_n = time.perf_counter(), self.n
        if self._bar is not None:
            self._bar.reset(self.total)
            self._bar.set_postfix_str(text, refresh=False)

    def update(self, n: int = 1, text: str = None):
        interrupt.check()
        self.n += n
        if self._bar is not None:
            if text is not None:
                self._bar.set_postfix_str(text, refresh=False)
            self._bar.update(n)
        elif self.enabled and time.perf_counter() - self._last_line >= LINE_EVERY_S and self.n < self.total:
            self._last_line = time.perf_counter()
            self._line(f"{self.n}/{_count(self.total, self.unit)}, {self._left()}" + (f"; {text}" if text else ""))

    def _left(self) -> str:
        """The time left at the rate since the clock last started (at most: work may stop early)."""
        now = time.perf_counter()
        done = self.n - self._run_n
        rate = (now - self._run_start) / max(done, 1)
        return f"{now - self._start:.0f} s so far, at most about {rate * (self.total - self.n):.0f} s left"

    def close(self, state: str):
        """End with the state the work stopped in; a run that stopped early reads as finished."""
        if not self.enabled or self._closed:
            return
        elapsed = time.perf_counter() - self._start
        self._stop.set()
        if self._bar is None:
            self._timer.cancel()
            with self._lock:
                self._closed = True
                if self._shown:
                    self._write(f"{state} ({self.n}/{_count(self.total, self.unit)}, {elapsed:.1f} s)")
            return
        self._closed = True
        if 0 < self.n < self.total:
            self._bar.total = self.n
        self._bar.set_postfix_str(state, refresh=False)
        self._bar.close()

    def __enter__(self):
        return self

    def __exit__(self, kind, value, traceback):
        self.close("interrupted" if kind is not None else "done")


def _count(n, unit):
    """'1 batch', '2 batches', '3 sweeps'."""
    return f"{n} {unit}" if n == 1 else f"{n} {unit}{'es' if unit.endswith(('ch', 's')) else 's'}"


class Counting:
    """An engine whose ``traces`` and ``summaries`` calls advance a :class:`Progress` by one batch each.

    For studies that run their batches one after another without reporting (the
    velocity sweeps): everything else is the wrapped engine's.
    """

    def __init__(self, engine, progress: Progress):
        self._engine, self._progress = engine, progress

    def traces(self, params, signals, *args, **kwargs):
        out = self._engine.traces(params, signals, *args, **kwargs)
        rollouts, steps = out.x_mm.shape
        self._progress.update(1, f"{rollouts} punctures × {steps} steps done")
        return out

    def summaries(self, params, signals, summary, index, **kwargs):
        out = self._engine.summaries(params, signals, summary, index, **kwargs)
        self._progress.update(1, f"{len(index)} punctures × {len(signals.t)} steps done")
        return out

    def __getattr__(self, name):
        return getattr(self._engine, name)
