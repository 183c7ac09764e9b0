"""Identification of the tissue's parameters from recordings: the driver, its result, the fitness
landscape."""
