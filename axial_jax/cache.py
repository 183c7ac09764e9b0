"""JAX's persistent compilation cache, shared by the command line, the benchmarks and the notebooks."""

import os


def compile_cache():
    """A persistent JAX compilation cache (``AXIAL_JAX_CACHE``, empty for none), so repeated runs skip
    the compiles."""
    import jax

    path = os.environ.get("AXIAL_JAX_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "axial_jax", "jax"))
    if path:
        jax.config.update("jax_compilation_cache_dir", path)
        # every compile, also the small ones: uncached, each costs a process about 50 ms
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
