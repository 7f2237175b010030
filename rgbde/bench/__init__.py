"""Benchmarks whose numbers the CLI prints; each returns plain dicts."""

from rgbde.bench.render import bench_render

__all__ = ["bench_render"]
