"""Speed: run each benchmark from the repository's root as `python -m benchmarks.NAME`
(bench_sps, bench_sumtree, profile_step); benchmarks/README.md reads their outputs, which are
kept in results/speed/. Each prints the provenance of what it timed first."""
