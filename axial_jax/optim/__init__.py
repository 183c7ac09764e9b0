"""The optimisers: Levy flight, the swarm core, adaptive PSO and cuckoo-search PSO, the gradient polish,
Gauss-Newton intervals and the velocity curve's polynomial fit. Know no study."""
