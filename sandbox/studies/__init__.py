"""Studies built from many runs: density sweeps, the stability map and the benchmarks."""
