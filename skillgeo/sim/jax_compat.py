"""The one place where skillgeo touches private JAX API (pinned: jax 0.10.x): an explicit opt-in.

MJX on CPU: a vmapped ``mjx.step`` of Nao-sized models (nv >= 32, batch 16-64) hangs at 0% CPU
inside jaxlib's batched LAPACK Cholesky custom call (see shared/DEPENDENCY-NOTES.md).  Routing
``cholesky_p`` on the CPU platform to XLA's own lowering (the one used on other platforms)
avoids the custom call.  Nothing happens at import: :func:`use_xla_cholesky_on_cpu` (called by the
code that runs MJX batches, e.g. ``skillgeo.robots.nao.rollout``'s entry points) changes the
lowering for the whole process (:func:`restore_lapack_cholesky_on_cpu` undoes it for later programs).
It is idempotent; if the private symbol is missing (another JAX
version) it returns False and changes nothing (GPU runs do not need it).
"""

from __future__ import annotations

_APPLIED = False


def use_xla_cholesky_on_cpu() -> bool:
    """Register XLA's Cholesky lowering for ``platform="cpu"`` (process-wide, from now on); returns
    whether it is in place."""
    global _APPLIED
    if _APPLIED:
        return True
    try:
        from jax._src.lax import linalg as _linalg  # private
        from jax.interpreters import mlir

        lowering = _linalg._cholesky_lowering
        mlir.register_lowering(_linalg.cholesky_p, lowering, platform="cpu")
    except (AttributeError, ImportError):  # pragma: no cover - other JAX versions
        return False
    _APPLIED = True
    return True


def restore_lapack_cholesky_on_cpu() -> bool:
    """Undo :func:`use_xla_cholesky_on_cpu` for the programs lowered from now on (jaxlib's LAPACK lowering
    for ``platform="cpu"`` again; programs already compiled keep theirs); returns whether it is in place.
    For a process that audits its programs' LAPACK calls after running MJX batches (the test suite)."""
    global _APPLIED
    if not _APPLIED:
        return True
    try:
        from jax._src.lax import linalg as _linalg  # private
        from jax.interpreters import mlir

        mlir.register_lowering(_linalg.cholesky_p, _linalg._cholesky_cpu_lowering, platform="cpu")
    except (AttributeError, ImportError):  # pragma: no cover - other JAX versions
        return False
    _APPLIED = False
    return True


def xla_cholesky_on_cpu_in_use() -> bool:
    """Whether :func:`use_xla_cholesky_on_cpu` has taken effect in this process."""
    return _APPLIED


def cpu_cholesky_uses_lapack() -> bool:
    """Whether a jitted batched Cholesky on CPU lowers to a LAPACK custom call (the hanging path)."""
    import jax
    import jax.numpy as jnp

    x = jnp.broadcast_to(jnp.eye(4), (3, 4, 4))
    txt = jax.jit(lambda a: jnp.linalg.cholesky(a)).lower(x).as_text()  # fresh: no lowering cache
    return "lapack" in txt.lower() or "potrf" in txt.lower()


__all__ = ["use_xla_cholesky_on_cpu", "restore_lapack_cholesky_on_cpu", "xla_cholesky_on_cpu_in_use",
           "cpu_cholesky_uses_lapack"]
