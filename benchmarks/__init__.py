"""Speed and memory: run each benchmark from the repository's root as `python -m benchmarks.NAME`
(bench_sps, bench_sumtree, profile_step, grader_memory); benchmarks/README.md and
coursework/README.md read their outputs, which are kept in results/speed/. Each prints the
provenance of what it measured first."""
