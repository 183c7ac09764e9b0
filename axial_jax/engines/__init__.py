"""The engines that roll the needle-tissue scene out: MJX (the reference), the exact reduced engine,
native MuJoCo; batches laid over devices; the twin's simulated references."""

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()):  # MJX prints that its optional Warp backend is absent
    from mujoco import mjx  # noqa: F401
