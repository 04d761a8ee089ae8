"""Taichi 1.7's compiler, made faster where it repeats itself: the source positions.

Before it builds a statement of a kernel, Taichi's AST transformer formats that
statement's source excerpt (file, line, the code and a caret line, each wrapped
by textwrap.TextWrapper) for its error messages and debug info, whether or not
an error comes (taichi/lang/ast/ast_transformer_utils.py, get_pos_info). A run
builds about 20 000 such nodes, mostly the same few thousand again and again (a
ti.func is transformed anew wherever it is inlined, in every kernel and in every
World), and formatting them took 0.73 s of a 3.0 s start of the 3000-disk
benchmark run (4413 distinct of 20 318 calls; measured on the 2-core AMD EPYC
VM). memoize_source_positions() keeps each excerpt once formatted: the text is
a function of the node's position and its function's source alone, so it is the
same string Taichi would have made. Applied only to the Taichi version the
project pins (the method is private and may change).
"""

PATCHED_VERSION = (1, 7)

# Taichi's offline cache of compiled kernels keeps 100 MB by default and, past that, drops its
# least recently used quarter (Taichi 1.7: offline_cache_max_size_of_files, cleaning policy
# "lru", factor 0.25). Field shapes are compiled into the kernels, so every bed size has kernels
# of its own (3 kB to 1 MB a file, median 21 kB): after a session's test suites and benchmarks
# the cache held 3006 files (104 MB), and the 3000-disk benchmark run had been dropped from it
# and compiled again, 21.2 s in the run against 7.4 s once cached (2-core AMD EPYC VM, 2026-12-22).
# Passed to ti.init by workbench.session and the test fixtures.
OFFLINE_CACHE_BYTES = 1 << 30


def memoize_source_positions() -> bool:
    """Memoize Taichi's per-node source excerpts; True when applied (idempotent)."""
    import taichi as ti
    from taichi.lang.ast import ast_transformer_utils as utils

    ctx = getattr(utils, "ASTTransformerContext", None)
    original = getattr(ctx, "get_pos_info", None)
    if original is None or tuple(ti.__version__[:2]) != PATCHED_VERSION:
        return False
    if getattr(original, "memoized", False):
        return True
    excerpts: dict[tuple, str] = {}

    def get_pos_info(self, node):
        body = getattr(node, "body", None)
        key = (self.file, self.lineno_offset, self.indent, self.func.func.__name__, type(node).__name__,
               node.lineno, node.end_lineno, node.col_offset, node.end_col_offset,
               body[0].lineno if isinstance(body, list) and body else None)
        text = excerpts.get(key)
        if text is None:
            text = excerpts[key] = original(self, node)
        return text

    get_pos_info.memoized = True
    get_pos_info.original = original
    ctx.get_pos_info = get_pos_info
    return True
