"""The engines that roll the needle-tissue scene out: MJX (the reference), the exact reduced engine,
native MuJoCo; batches laid over devices; the twin's simulated references."""

import contextlib
import io
import sys


def load_mjx():
    """``mujoco.mjx``, imported on first use (a second on a 2-core CPU, for its mesh collisions' trimesh and
    SciPy): a command whose engines run no MJX never imports it. The first import's note that MJX's optional
    Warp backend is absent is kept off stdout."""
    if "mujoco.mjx" not in sys.modules:
        with contextlib.redirect_stdout(io.StringIO()):
            from mujoco import mjx  # noqa: F401
    from mujoco import mjx

    return mjx
