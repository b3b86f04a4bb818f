"""Investigation tools kept apart from the core: the fused reference loop, the PyTorch baseline,
the scale experiments and the calibration table. Each runs as `python -m tapd_jax.tools.<name>`."""
