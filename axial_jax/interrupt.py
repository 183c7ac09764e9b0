"""SIGINT for the command line: one line ``axial-jax: interrupted``, exit status 130, never lost.

Outside a run (while the command line imports JAX and MuJoCo, or exits) the handler ends the
process at once: nothing is being written. During a run (:func:`during_run`) the first SIGINT
raises ``KeyboardInterrupt``, so the run unwinds and removes what it staged; a second one ends
the process at once. Python drops an exception raised inside a ``__del__`` or a callback, and a
library may catch it (trimesh wraps any exception of its optional imports, which MJX loads during
a run), so the interrupt is also remembered: each step of a long loop (:mod:`axial_jax.progress`)
and a result's final rename check it (:func:`check`), and the command line returns 130 for a run
that went on or failed after it; such a dropped interrupt is not printed as an
"Exception ignored" traceback (``sys.unraisablehook``), since it is remembered. Python runs the handler
between bytecodes, so inside a long compiled call it takes effect when that call returns.
"""

import _signal as signal  # the C module, loaded at start-up: ``signal`` first imports enum (25 ms)
import os
import sys

LINE = b"axial-jax: interrupted\n"
STATUS = 130

_state = {"running": False, "requested": False}


def _exit():
    os.write(2, LINE)
    os._exit(STATUS)


def _handler(signum, frame):
    if _state["running"] and not _state["requested"]:
        _state["requested"] = True
        raise KeyboardInterrupt
    _exit()


def _install():
    """The handler; the one before it, or None where this is not the main thread (only it may set one)."""
    try:
        return signal.signal(signal.SIGINT, _handler)
    except ValueError:
        return None


def install_for_command_line():
    """The handler, before the heavy imports, when this process is the ``axial-jax`` command line (its script,
    or ``python -m axial_jax`` while the package imports); a program that imports the library keeps its own."""
    if os.path.basename(sys.argv[0]) in ("axial-jax", "-m"):
        _install()


class during_run:
    """Within: SIGINT raises ``KeyboardInterrupt`` once (then ends the process); the handler before is restored,
    and so is ``sys.unraisablehook``, which meanwhile keeps a dropped interrupt (a garbage-collection callback's,
    say) off stderr."""

    def __enter__(self):
        self.before, self.hook = _install(), sys.unraisablehook
        _state.update(running=self.before is not None, requested=False)
        sys.unraisablehook = self._unraisable

    def __exit__(self, *exc):
        _state["running"] = False
        sys.unraisablehook = self.hook
        if self.before is not None:
            signal.signal(signal.SIGINT, self.before)

    def _unraisable(self, unraisable):
        if not (issubclass(unraisable.exc_type, KeyboardInterrupt) and _state["requested"]):
            self.hook(unraisable)


def requested() -> bool:
    """Whether a SIGINT came during the run."""
    return _state["running"] and _state["requested"]


def check():
    """Raise ``KeyboardInterrupt`` if a SIGINT came during the run (one an exception handler may have dropped)."""
    if requested():
        raise KeyboardInterrupt
