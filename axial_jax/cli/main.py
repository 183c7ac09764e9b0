"""The ``axial-jax`` command line. Bad input: one line on stderr, exit status 2."""

import argparse
import gc
import importlib
import os
import sys
import warnings

from axial_jax import inputs, interrupt
from axial_jax.cache import compile_cache
from axial_jax.errors import InputError
from axial_jax.output import checks as outputs
from axial_jax.version import __version__

COMMANDS = {
    "simulate": "simulate a reference puncture (CSV: t_s,x_mm,force_N,deformation_mm,...)",
    "identify": "identify tissue and rig parameters with the adaptive PSO + Levy swarm",
    "report": "a result directory (identify, compensate, velocity) as one HTML file",
    "velocity": "optimal insertion velocity: sweeps, polynomial fit, CS-PSO, surface",
    "landscape": "fitness over a (k, c) grid: which combination the data fix",
    "compensate": "positioning and depth experiments with and without axial compensation",
}
"""Each command and its one-line help."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise InputError(message)


def parser() -> argparse.ArgumentParser:
    """The command line's parser: every command's arguments (:mod:`axial_jax.cli.flags`), built without JAX."""
    p = _Parser(prog="axial-jax", description="The axial-jax command line: needle-tissue identification "
                "and axial compensation (units: mm, s, N).")
    p.add_argument("--version", action="version", version=f"axial-jax {__version__}")
    p.add_argument("--distributed", action="store_true",
                   help="call jax.distributed.initialize() first, to run one command over several hosts "
                        "(every process runs the same command; the cluster is detected from the environment)")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, help in COMMANDS.items():
        importlib.import_module(f"axial_jax.cli.flags.{name}").register(sub.add_parser(name, help=help))
    return p


def _distributed():
    """Join the cluster the environment describes; none found is one line, not a traceback."""
    import jax

    try:
        jax.distributed.initialize()
    except Exception as e:  # jax raises ValueError or RuntimeError, depending on what is missing
        reason = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise InputError(f"--distributed: no cluster to join ({reason})") from None


def main(argv=None) -> int:
    """Run the command ``argv`` (default ``sys.argv[1:]``) in this process; its exit status."""
    return _main(argv, process=False)


def _main(argv, process: bool) -> int:
    """:func:`main`; ``process``: the command is the process's (:func:`console`), whose collector it tunes.

    The arguments, the output path and the inputs' presence are checked before the command's module imports the
    library (and with it JAX): a refusal or ``--help`` answers at once."""
    # the library's warnings land in each result and its summary: printed once, by the command
    warnings.filterwarnings("ignore", category=UserWarning, module="axial_jax")
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = parser().parse_args(argv)
        outputs.check(args)
        inputs.present(args)
    except (InputError, OSError) as e:
        return _refused(e)
    command = importlib.import_module(f"axial_jax.cli.{args.command}")  # a SIGINT from now on ends the process
    if process:
        _collect_less()
    with interrupt.during_run():
        return _run(command.run, args)


GC_YOUNG_THRESHOLD = 10_000
"""Allocations between collections of the youngest generation (Python's default 700): tracing a program allocates
many short-lived objects, and the default collects some 500 times in a default ``identify``."""


def _collect_less():
    """The command's imports kept out of every later garbage collection (they live as long as the process), and
    young objects collected less often: a third of a second of a default ``identify`` on two cores. Only where the
    command is the process: a caller of :func:`main` keeps its collector as it is."""
    gc.freeze()
    gc.set_threshold(GC_YOUNG_THRESHOLD, *gc.get_threshold()[1:])


def _refused(e) -> int:
    """Bad input (an :class:`InputError`), or an ``OSError`` writing the result (disk full, permissions changed
    during the run): one line, exit status 2."""
    if isinstance(e, InputError):
        print(f"axial-jax: error: {e}", file=sys.stderr)
    else:
        where = f"{e.filename}: " if e.filename else ""
        print(f"axial-jax: error: {where}{e.strerror or e}", file=sys.stderr)
    return 2


def _run(run, args) -> int:
    """The command's exit status: 0, 2 for bad input, 130 for SIGINT (also one an exception handler dropped, or
    turned into another error: an import it broke off, say)."""
    try:
        if args.distributed:
            _distributed()
        compile_cache()
        status = run(args) or 0
        interrupt.check()
        return status
    except KeyboardInterrupt:
        return _interrupted()
    except (InputError, OSError) as e:
        return _interrupted() if interrupt.requested() else _refused(e)
    except Exception:
        if interrupt.requested():
            return _interrupted()
        raise


def _interrupted() -> int:
    print(interrupt.LINE.decode().strip(), file=sys.stderr)
    return interrupt.STATUS


def console():
    """The ``axial-jax`` script and ``python -m axial_jax``: :func:`main`'s status as the process's. After a SIGINT
    the process ends at once: a compile another thread still runs must not crash the interpreter's teardown.
    No command renders with OpenGL, so MuJoCo loads no GL library (a tenth of a second) unless ``MUJOCO_GL`` says."""
    os.environ.setdefault("MUJOCO_GL", "disable")
    status = _main(None, process=True)
    if status == interrupt.STATUS:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    sys.exit(status)


if __name__ == "__main__":
    console()
