"""Axial compensation: the Fig. 9 controller, seeded trials and tissue presets, the positioning, depth
and tissue experiments, patient cohorts and their plans."""
