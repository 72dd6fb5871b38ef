# The `mocap` command-line program (build/bin/mocap) and the benchmarks.
