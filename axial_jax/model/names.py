"""The named parameters' names and their fixed default boxes, as data: the command line lists them in its help
without importing the model (:mod:`axial_jax.model.parameters` holds what they mean and do)."""

FIXED_BOXES = {
    "k_N_per_mm": (1.612, 3.164),
    "c_Ns_per_mm": (0.1, 2.0),
    "puncture_force_N": (0.1, 10.0),
    "cutting_force_N": (0.01, 3.0),
    "tip_stiffness_N_per_mm": (0.05, 50.0),
    "tip_stiffening_per_mm": (0.01, 2.0),
    "friction_scale": (0.1, 10.0),
    "friction_static_ratio": (1.0, 20.0),
    "friction_viscous_Ns_per_mm2": (1e-5, 0.1),
    "force_bias_N": (-0.5, 0.5),
}
"""Default boxes that do not depend on the value."""

DEFAULT_FIT = ("k_N_per_mm", "c_Ns_per_mm")
"""The paper's identification: k and c."""

LAYER_NAMES = ("depth_mm", "force_N", "stiffness_N_per_mm", "stiffening_per_mm", "rupture_mm")
"""Each internal layer's parameters, ``layerI_`` + these (the :class:`~axial_jax.model.tissue.Layer` fields)."""
