"""Unit conversions between the user's mm·s·N and MuJoCo's SI."""

MM = 1e-3
"""Metres per millimetre."""


def mm_to_m(x):
    """Millimetres to metres."""
    return x * MM


def m_to_mm(x):
    """Metres to millimetres."""
    return x / MM


def per_mm_to_per_m(x):
    """A coefficient per millimetre (N/mm, N·s/mm) to per metre (N/m, N·s/m)."""
    return x / MM


def per_m_to_per_mm(x):
    """A coefficient per metre (N/m, N·s/m) to per millimetre (N/mm, N·s/mm)."""
    return x * MM
