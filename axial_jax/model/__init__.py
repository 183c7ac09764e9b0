"""The physical model: the Kelvin tissue, friction, the drive, the in-loop interaction, the objective,
the scene that carries them and the named parameters an identification searches. Knows no engine."""
