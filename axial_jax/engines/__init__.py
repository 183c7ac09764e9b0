"""The engines that roll the needle-tissue scene out: MJX (the reference), the exact reduced engine,
native MuJoCo; batches laid over devices; the twin's simulated references."""
