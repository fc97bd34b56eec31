"""Every matrix product in skillgeo's programs is traced at full float32 precision.

On GPUs XLA's default float32 product is TensorFloat-32; under it the geodesic loop's
convergence test never triggers (see skillgeo/_jit.py).  CPUs ignore the precision, so the check is
on the lowered program: each `dot_general` must carry precision HIGHEST.
"""

from __future__ import annotations

import re

import jax
import numpy as np
import pytest

import skillgeo as sg
from skillgeo.geodesics import constrained as constrained_mod
from skillgeo.geodesics import reaching as reach_mod
from skillgeo.geodesics import unconstrained as geodesic_mod
from skillgeo.manifold import lsml as fit_mod


def _spy(monkeypatch, module, name):
    """Replace module.name (a jitted function) by a wrapper that records its last arguments."""
    original = getattr(module, name)
    seen = {}

    def spy(*args, **kwargs):
        seen["args"], seen["kwargs"] = args, kwargs
        return original(*args, **kwargs)

    monkeypatch.setattr(module, name, spy)
    return original, seen


def _dot_precisions(text: str) -> list[str]:
    """The precision of every dot_general in a StableHLO module ('DEFAULT' where none is printed)."""
    out = []
    for line in text.splitlines():
        if "stablehlo.dot_general" in line:
            m = re.search(r"precision = \[(\w+), (\w+)\]", line)
            out.append("DEFAULT" if m is None else f"{m.group(1)},{m.group(2)}")
    return out


def _assert_highest(original, seen):
    text = original.lower(*seen["args"], **seen["kwargs"]).as_text()
    precisions = _dot_precisions(text)
    assert precisions, "no matrix product found in the lowered program"
    bad = [p for p in precisions if p != "HIGHEST,HIGHEST"]
    assert not bad, f"{len(bad)} of {len(precisions)} dot_general ops below HIGHEST: {sorted(set(bad))}"


def test_geodesic_constrained_project_products_are_highest(cap_model, monkeypatch):
    a = np.array([np.sin(0.6), 0.0, np.cos(0.6)])
    b = np.array([0.0, np.sin(0.6), np.cos(0.6)])
    for module, name, call in [
        (geodesic_mod, "_geodesic_jit", lambda: sg.geodesic(cap_model, np.stack([a, b]), np.stack([b, a]))),
        (constrained_mod, "_constrained_jit",
         lambda: sg.constrained_geodesic(cap_model, a, b, np.array([[0.3, 0.3, 0.9]]))),
        (reach_mod, "_project_jit", lambda: sg.project(cap_model, a)),
    ]:
        original, seen = _spy(monkeypatch, module, name)
        call()
        _assert_highest(original, seen)


@pytest.mark.parametrize("public", ["tangent", "tangent_basis", "projector"])
def test_model_kernels_are_highest_under_a_users_jit(cap_model, public):
    """The un-jitted kernels ask for full precision themselves, also inside a plain `jax.jit`."""
    fn = jax.jit(getattr(sg, public))
    precisions = _dot_precisions(fn.lower(cap_model, np.array([0.1, 0.2, 0.97])).as_text())
    assert precisions and all(p == "HIGHEST,HIGHEST" for p in precisions), precisions


@pytest.mark.parametrize("layout", ["restart", "edge"])  # the CPU's and the GPU's edge passes
def test_fit_products_are_highest(cap_data, monkeypatch, layout):
    X, _ = cap_data
    original, seen = _spy(monkeypatch, fit_mod, "als_restarts")
    sg.fit(X[:120], sg.neighborhood_graph(X[:120]), 2, 6, key=jax.random.key(0), restarts=2,
           options=sg.FitOptions(max_iter=3, layout=layout))
    _assert_highest(original, seen)
