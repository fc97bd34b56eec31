"""`jit` for skillgeo's entry points: traced at full float32 matrix-product precision.

XLA:GPU runs float32 matrix products in TensorFloat-32 by default (10-bit mantissa inputs), which
is enough for neural networks but not for geometry: on an H200 the geodesic loop's convergence
test (largest point move <= 1e-6 of the length) never fires under TF32 and every path runs to its
iteration cap (30.6k paths/s at batch 4,096, all at 300 iterations; 187k paths/s, median 26
iterations, at full precision; `benchmarks/ROOFLINE.md`).  CPUs compute float32 products exactly
either way, and float64 is unaffected.  The setting applies while a function is traced, so it
holds for every product inside skillgeo's programs and leaves the caller's own code alone.
"""

from __future__ import annotations

import functools

import jax

__all__ = ["MATMUL_PRECISION", "jit"]

MATMUL_PRECISION = "highest"


def jit(fn=None, **jit_kwargs):
    """`jax.jit(fn, **jit_kwargs)`, tracing fn under `jax.default_matmul_precision(MATMUL_PRECISION)`.

    Usable as `jit(fn)`, `@jit` or `partial(jit, static_argnames=...)`.
    """
    if fn is None:
        return functools.partial(jit, **jit_kwargs)

    @functools.wraps(fn)
    def traced(*args, **kwargs):
        with jax.default_matmul_precision(MATMUL_PRECISION):
            return fn(*args, **kwargs)

    return jax.jit(traced, **jit_kwargs)
