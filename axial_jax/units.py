"""Unit conversions between the user's mm·s·N and MuJoCo's SI: the one place they are written.

Lengths and speeds are mm and mm/s at every user-facing surface and m, m/s inside MJCF/MJX;
coefficients are per mm (N/mm, N·s/mm, 1/mm) or per mm² (N/mm², N·s/mm²) outside and per m or
per m² inside. Each function is the floating-point operation its callers have always used:
``x * 1e3`` and ``x / 1e-3`` round differently (in float32 they differ in the last bit for most
x), so the rollout parameters keep their division (:func:`per_mm_to_per_m_divided`).
"""

MM = 1e-3
"""Metres per millimetre."""

MM_PER_M = 1e3
"""Millimetres per metre (a recording's length column in m)."""

MM_PER_UM = 1e-3
"""Millimetres per micrometre (a recording's length column in µm)."""

S_PER_MS = 1e-3
"""Seconds per millisecond (a recording's time column in ms)."""

N_PER_MN = 1e-3
"""Newtons per millinewton (a recording's force column in mN)."""


def mm_to_m(x):
    """Millimetres (or mm/s) to metres (or m/s): ``x * 1e-3``."""
    return x * MM


def m_to_mm(x):
    """Metres (or m/s) to millimetres (or mm/s): ``x * 1e3``."""
    return x * MM_PER_M


def per_mm_to_per_m(x):
    """A coefficient per millimetre (N/mm, N·s/mm) to per metre (N/m, N·s/m): ``x * 1e3``."""
    return x * MM_PER_M


def per_mm_to_per_m_divided(x):
    """:func:`per_mm_to_per_m` as ``x / 1e-3``: the rollout parameters' conversion
    (:func:`axial_jax.model.interaction.make_params`, :func:`axial_jax.model.parameters.apply`), whose
    float32 rounding every identification has followed."""
    return x / MM


def per_m_to_per_mm(x):
    """A coefficient per metre (N/m, N·s/m) to per millimetre (N/mm, N·s/mm): ``x * 1e-3``."""
    return x * MM


def per_mm2_to_per_m2(x):
    """A coefficient per square millimetre (N/mm², N·s/mm²) to per square metre: ``x * 1e6``."""
    return x * 1e6


def per_m2_to_per_mm2(x):
    """A coefficient per square metre (N/m², N·s/m²) to per square millimetre: ``x * 1e-6``."""
    return x * 1e-6


def kPa_to_N_per_mm2(x):
    """A pressure in kPa to N/mm²: ``x * 1e-3``."""
    return x * 1e-3
