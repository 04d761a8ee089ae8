"""Taichi state and kernels. The modules' texts are kept as the package is imported, so a kernel
compiled late in a run reads the source it was imported from (compile_speed.snapshot_sources)."""
from .compile_speed import snapshot_sources

snapshot_sources(__path__[0])
