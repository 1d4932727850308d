"""Benchmarks of refdem beside YADE: throughput and memory (:mod:`bench.throughput`), colliders
(:mod:`bench.colliders`). Command line: ``demval bench``; results in ``<out>/bench/``."""
