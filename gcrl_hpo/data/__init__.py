"""OGBench datasets: names, loading and validation, offline generation, and the goal-conditioned sampler."""
