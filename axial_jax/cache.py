"""The persistent caches, shared by the command line, the benchmarks and the notebooks: JAX's compiled
programs, and the twin's noise-free references (:mod:`axial_jax.engines.twin`) beside them."""

import functools
import hashlib
import os
from pathlib import Path

DEFAULT = os.path.join(os.path.expanduser("~"), ".cache", "axial_jax", "jax")
"""The compile cache's directory where ``AXIAL_JAX_CACHE`` is not set."""


def directory():
    """The compile cache's directory: ``AXIAL_JAX_CACHE``, else the default; None where it is empty."""
    return os.environ.get("AXIAL_JAX_CACHE", DEFAULT) or None


def compile_cache():
    """A persistent JAX compilation cache (``AXIAL_JAX_CACHE``, empty for none), so repeated runs skip
    the compiles."""
    import jax

    path = directory()
    if path:
        jax.config.update("jax_compilation_cache_dir", path)
        # every compile, also the small ones: uncached, each costs a process about 50 ms
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


def entries(kind: str):
    """Where the package caches its own results of ``kind`` (``twin``: the twin's references, ``mjx_data``: the
    size of a model's MJX data): that folder in the compile cache's directory. That is ``AXIAL_JAX_CACHE``
    where it is set (empty: no cache), else the directory JAX's compile cache was given in this process
    (:func:`compile_cache`, as the command line does); None for no cache. A library user who turned no cache
    on writes none."""
    path = os.environ.get("AXIAL_JAX_CACHE")
    if path is None:
        import jax

        path = jax.config.jax_compilation_cache_dir
    return os.path.join(path, kind) if path else None


def twin_directory():
    """Where the twin's references are cached (:func:`entries` ``twin``), or None."""
    return entries("twin")


def store(folder, name, write):
    """A cache entry ``folder/name`` written atomically by ``write(file)`` (into a temporary file in ``folder``,
    then renamed, readable by all as the compile cache's files are); a cache that cannot be written is no
    error, and no partial entry is left."""
    import tempfile

    tmp = None
    try:
        os.makedirs(folder, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".tmp-", suffix=os.path.splitext(name)[1],
                                         delete=False) as f:
            tmp = f.name
            write(f)
        os.chmod(tmp, 0o644)
        os.replace(tmp, os.path.join(folder, name))
    except OSError:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


@functools.cache
def source_digest() -> str:
    """SHA-256 of the package's own source (every ``.py`` file, by path and content): a cached result made by
    other code is never taken for this code's."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def digest(*parts) -> str:
    """SHA-256 (hex) of a cached result's ``parts`` together with what any result depends on: the package's
    source and the versions of JAX, jaxlib, MuJoCo and NumPy, and the float width."""
    import jax
    import jaxlib
    import mujoco
    import numpy as np

    common = (source_digest(), f"jax {jax.__version__}", f"jaxlib {jaxlib.__version__}",
              f"mujoco {mujoco.__version__}", f"numpy {np.__version__}", f"x64 {bool(jax.config.jax_enable_x64)}")
    return hashlib.sha256("\n".join(map(str, (*parts, *common))).encode()).hexdigest()


def model_digest(model) -> str:
    """SHA-256 of a compiled MjModel (MuJoCo's binary of it: every array and option the model holds)."""
    import mujoco
    import numpy as np

    buf = np.zeros(mujoco.mj_sizeModel(model), np.uint8)
    mujoco.mj_saveModel(model, None, buf)
    return hashlib.sha256(buf.tobytes()).hexdigest()
