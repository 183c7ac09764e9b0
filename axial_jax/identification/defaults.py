"""What an identification from recordings does by default: plain numbers, so the command line states them in its
help without importing the library (:class:`~axial_jax.identification.config.IdentifyConfig` ``.recording()``)."""

RECORDING_SWARMS = 4
"""Independent swarms of an identification from recordings, by default: the best is reported, and how many agree."""

RESTART_FACTOR = 3.0
"""On recordings, a swarm that stalls above this factor of its noise floor starts afresh (by default)."""

RECORDING_OBJECTIVE = "iae"
"""The fitness on recordings of the force alone, by default: every sample's error counts alike (the paper's ITAE,
kept where a deformation channel is recorded, weighs an error by its time, so an insertion curve's onset and
first rupture count least)."""

RECORDING_PRESLIDING_MM = 0.1
"""The friction's presliding travel on recordings of the force alone, by default, mm: the bristles of the scene's
phantom yield over Fs/σ0 = 2.3 mm (a soft bristle for a twin stable at any tissue it searches), so on such a
recording the fitted friction would build up over millimetres after each rupture, where a real needle's slides at
once (docs/model.md §3.5). A recording with a deformation channel keeps the scene's: it is the twin's own setup."""

REFINE_ROUNDS = 40
"""Rounds of the least-squares finish after the swarms on recordings, at the most (the pattern search's batches)."""
