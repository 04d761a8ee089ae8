"""The packing workbench: dense granular beds by the Imaginary Coating Algorithm and Simulated Annealing."""
import os

# Taichi prints a version banner on import; the workbench reports versions in its summaries instead.
os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")

__version__ = "0.1.0"
