"""axial_jax: needle-tissue identification and axial compensation on MuJoCo MJX."""
