"""Prediction of another recording of the same tissue: the identified tissue, only the rig re-fitted.

A fit says how well a model can be drawn through its own data; a validation says how well
the identified tissue predicts a recording it has not seen. The tissue (every identified
parameter but the offsets) is held at the identification's best estimate, and only the new
recording's rig offsets (``contact_mm``, ``force_bias_N``: where its tip met the surface and
its sensor's tare, which differ between recordings) are fitted by a small swarm.
"""

import warnings
from dataclasses import replace

from axial_jax.identification import driver
from axial_jax.identification.config import Bounds, IdentifyConfig
from axial_jax.identification.result import Result
from axial_jax.model import parameters as params_lib
from axial_jax.optim import pso as pso_lib

SWARM = pso_lib.PSOConfig(n_particles=30, max_iterations=40, fit_target=0.0, stall_iterations=10)
"""The offsets' swarm: two parameters need few particles."""


def tissue_values(result: Result) -> dict:
    """The identified values of every free parameter but the offsets (a joint fit's first recording's)."""
    names, theta = result.names, result.row_best(0)
    if result.layout:
        names, theta = result.layout.free, result.layout.split(theta)[0]
    return {n: float(v) for n, v in zip(names, theta) if n not in params_lib.OFFSETS}


def validate(result: Result, reference, scene, scene_config, config: IdentifyConfig, engine=None,
             name: str | None = None) -> dict:
    """The identified tissue of ``result`` (made with ``scene_config`` and ``config``) predicting
    ``reference``: its rig offsets fitted, then its force R² and RMS (mm·s·N keys, for result.json)."""
    held = params_lib.with_values(scene_config, tissue_values(result))
    pset = result.parameters
    boxes = {params_lib.base_name(n): (lo, hi) for n, lo, hi in zip(pset.free, pset.lower, pset.upper)
             if params_lib.base_name(n) == "contact_mm"}  # the identification's contact box (each copy has it)
    offsets = replace(config, fit=params_lib.OFFSETS, bounds=Bounds(**boxes), pso=SWARM, joint=False,
                      per_recording=(), repeats=2, diagnostics=True, layers=None)  # the identified layers held
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fitted = driver.identify(reference, scene, held, offsets, engine=engine, progress=False)
    fit = fitted.fits[0]
    return {"file": name, "force_r2": fit["force_r2"], "force_rms_N": fit["force_rms_N"],
            "samples": len(reference.t_s),
            "parameters": {n: float(v) for n, v in zip(fitted.names, fitted.row_best(0))},
            "tissue": tissue_values(result), "warnings": [str(w.message) for w in caught]}
