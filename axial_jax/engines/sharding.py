"""Laying a batch of independent rollouts over several devices.

A 1-D ``Mesh`` over the batch axis; the vmapped rollout runs under ``shard_map``
with the batched inputs split over the devices and the shared ones replicated.
A batch that does not divide by the device count is padded with copies of its
first entry and the padding is dropped from the outputs, so callers never see it.
Rollouts are independent, so no collective runs and every device computes the
same per-rollout program it would alone.

Past one machine: call ``jax.distributed.initialize()`` in every process first
(``axial-jax --distributed ...``); ``jax.devices()`` then spans all hosts and the
same mesh covers them, with JAX's own multi-controller runtime.

A batch too large for the devices' memory is refused before anything is allocated
(:func:`check_batch`), with the numbers, instead of failing in XLA after the compile.
"""

import math
import os

import jax
import numpy as np
from jax.sharding import Mesh, PartitionSpec

from axial_jax.errors import InputError

AXIS = "batch"

FALLBACK_MEMORY_BYTES = 8 * 2**30
"""The memory a batch may use where JAX reports none for the device (the CPU): 8 GiB."""

TRACE_STEP_BYTES = 64
"""Bytes one rollout keeps per recorded step: the trace's signals and a controller's state, float32."""


def _size(n) -> str:
    """A byte count in binary units, e.g. 2.89 KiB."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024


def device_name() -> str:
    """The default JAX device, e.g. 'cpu' or 'NVIDIA H100 80GB HBM3 (gpu)': what a result records."""
    d = jax.devices()[0]
    kind = getattr(d, "device_kind", "") or ""
    return f"{kind} ({d.platform})" if kind and kind.lower() != d.platform else d.platform


def rollout_bytes(model, steps=0) -> int:
    """Bytes one rollout holds at least: its ``mjx.Data`` (measured) and ``steps`` recorded steps."""
    return data_bytes(model) + steps * TRACE_STEP_BYTES


_DATA_BYTES = {}


def data_bytes(model) -> int:
    """Bytes of the model's ``mjx.Data``, measured by its shapes; kept on disk beside the compile cache
    (:func:`axial_jax.cache.entries`), so a command that runs no MJX does not import it (a second)."""
    import json

    from axial_jax import cache

    key = cache.digest("mjx data bytes 1", cache.model_digest(model))
    if key in _DATA_BYTES:
        return _DATA_BYTES[key]
    folder = cache.entries("mjx_data")
    found = None
    if folder is not None:
        try:
            with open(os.path.join(folder, key + ".json")) as f:
                found = json.load(f)["bytes"]
        except Exception:  # none yet, unreadable or corrupt: measured afresh
            found = None
        if isinstance(found, bool) or not isinstance(found, int) or found <= 0:
            found = None
    if found is None:
        from axial_jax.engines import load_mjx

        mjx = load_mjx()
        data = jax.eval_shape(lambda: mjx.make_data(model))  # shapes only: nothing runs or compiles
        found = sum(leaf.size * leaf.dtype.itemsize for leaf in jax.tree_util.tree_leaves(data))
        if folder is not None:
            cache.store(folder, key + ".json", lambda f: f.write(json.dumps({"bytes": found}).encode()))
    _DATA_BYTES[key] = found
    return found


def check_batch(n_rollouts: int, bytes_per_rollout: int):
    """Refuse a batch whose rollouts cannot fit: the devices' memory where JAX reports it, else 8 GiB."""
    devices = jax.devices()
    limit = (devices[0].memory_stats() or {}).get("bytes_limit")
    cap = limit * len(devices) if limit else FALLBACK_MEMORY_BYTES
    where = (f"the {_size(cap)} of memory of {len(devices)} {devices[0].platform} device(s)" if limit else
             f"the {_size(cap)} allowed where JAX reports no device memory")
    need = n_rollouts * bytes_per_rollout
    if need > cap:
        raise InputError(f"a batch of {n_rollouts:,} rollouts needs at least {_size(need)} "
                         f"({_size(bytes_per_rollout)} each), beyond {where}; make the batch smaller")


def cpus(devices) -> bool:
    """Whether every one of ``devices`` is a CPU: work sized for a CPU's cores, where an accelerator wants
    larger batches and fewer programs."""
    return all(d.platform == "cpu" for d in devices)


def host():
    """The host CPU device, or None where JAX has no CPU backend."""
    try:
        return jax.devices("cpu")[0]
    except RuntimeError:
        return None


def host_devices():
    """``devices`` for an engine on the host CPU (None, all devices, where there is no CPU backend)."""
    cpu = host()
    return None if cpu is None else [cpu]


def host_cores():
    """``devices`` for an engine on every host CPU device (:func:`use_host_cores`; None, all devices, where
    there is no CPU backend): for work an identification splits between them (its swarms)."""
    return None if host() is None else jax.devices("cpu")


HOST_CORES_MAX = 8
"""Most CPU devices :func:`use_host_cores` makes (a batch padded to a multiple of many devices wastes more)."""


def use_host_cores(cores: int = None) -> int:
    """Before JAX starts its backends: one host CPU device per core (``jax_num_cpu_devices``; at most
    :data:`HOST_CORES_MAX`), so work on the host runs on every core, as on several accelerators (XLA runs a
    device's program on one thread): an identification's swarms (:func:`host_cores`) and, where the CPU
    is the only platform, every engine's batches (``axial-jax compensate`` calls it: its results are
    those of one device, bit for bit; a batch laid over the devices by ``shard_map`` need not be). Left as it is where JAX already started, or where the user set the CPU device count
    (``XLA_FLAGS`` ``--xla_force_host_platform_device_count``, ``JAX_NUM_CPU_DEVICES``). Returns the CPU
    devices asked for (0: left as it is)."""
    from jax._src import xla_bridge

    if (xla_bridge.backends_are_initialized() or "xla_force_host_platform_device_count" in os.environ.get(
            "XLA_FLAGS", "") or "JAX_NUM_CPU_DEVICES" in os.environ):
        return 0
    cores = cores or min(len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1,
                         HOST_CORES_MAX)
    if cores > 1:
        jax.config.update("jax_num_cpu_devices", cores)
    return cores if cores > 1 else 0


def on_host():
    """Arrays and computations made inside go to the host CPU (the default device where there is none).

    For work that is one long chain of small steps, one reference rollout or a few small swarms:
    there an accelerator waits on its kernel launches, and a CPU core runs the chain sooner.
    """
    return jax.default_device(host())


def mesh(devices=None) -> Mesh:
    """A batch mesh over ``devices``: None for all, an int n for the first n, or a list of devices."""
    available = jax.devices()
    if devices is None:
        chosen = available
    elif isinstance(devices, int):
        if not 1 <= devices <= len(available):
            raise InputError(f"devices must be in [1, {len(available)}] here, got {devices}")
        chosen = available[:devices]
    else:
        chosen = list(devices)
    return Mesh(np.array(chosen), (AXIS,))


def _leaves_axes(axes, tree):
    """Per-leaf batch axis (0 or None) of ``tree`` for a vmap-style ``in_axes`` prefix."""
    if axes is None or isinstance(axes, int):
        return jax.tree_util.tree_map(lambda _: axes, tree)
    return jax.tree_util.tree_map(lambda a, sub: _leaves_axes(a, sub), axes, tree,
                                  is_leaf=lambda x: x is None or isinstance(x, int))


def over_batch(batch_mesh: Mesh, fn, args, in_axes, size: int):
    """``fn(*args)`` (a function of a batch of ``size`` along ``in_axes``) laid out over ``batch_mesh``.

    Outputs must carry the batch on axis 0. With one device this is ``fn(*args)``.
    """
    n = batch_mesh.devices.size
    if n == 1:
        return fn(*args)
    padded = int(math.ceil(size / n)) * n
    axes = tuple(_leaves_axes(a, x) for a, x in zip(in_axes, args))

    def pad(x, axis):
        if axis is None or padded == size:
            return x
        return jax.numpy.concatenate([x, jax.numpy.repeat(x[:1], padded - size, axis=0)], axis=0)

    def spec(axis):
        return PartitionSpec(AXIS) if axis == 0 else PartitionSpec()

    is_axis = lambda x: x is None or isinstance(x, int)
    args = tuple(jax.tree_util.tree_map(lambda a, leaf: pad(leaf, a), a, x, is_leaf=is_axis)
                 for a, x in zip(axes, args))
    in_specs = tuple(jax.tree_util.tree_map(spec, a, is_leaf=is_axis) for a in axes)
    out = jax.shard_map(fn, mesh=batch_mesh, in_specs=in_specs, out_specs=PartitionSpec(AXIS),
                        check_vma=False)(*args)
    return jax.tree_util.tree_map(lambda y: y[:size], out)
