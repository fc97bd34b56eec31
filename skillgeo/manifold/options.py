"""`FitOptions`, the settings of `skillgeo.manifold.lsml.fit`, and their checks at the API boundary."""

from __future__ import annotations

import dataclasses

import numpy as np

__all__ = ["FitOptions", "MAX_HOLDOUT", "is_int", "positive_float", "validate_options"]

# the largest held-out share of the samples (`FitOptions.holdout`)
MAX_HOLDOUT = 0.5


@dataclasses.dataclass(frozen=True)
class FitOptions:
    """Regularisers, stopping rule, start and edge chunk size of `fit` (the maths: `skillgeo.manifold.lsml`).

    stop: "objective" (default) stops a restart when the relative decrease of L per alternation
      is <= tol; "tangent" when the tangent planes at the centres moved by <= tol_tangent (root
      sum of squared sines of the principal angles, largest over the centres) in one alternation;
      "heldout" when the relative residual on held-out edges has not improved by a factor
      (1 - tol_heldout) for `patience` alternations (early stopping: a fraction `holdout` of the
      samples, drawn from the key, is held out, and the fit learns from the edges between the
      others; `FitDiagnostics.heldout_history` records that residual, and the restart with the
      lowest final held-out residual is kept).  Every rule stops at max_iter alternations at the
      latest; `FitDiagnostics.n_iter` says how many ran.
    holdout, patience, tol_heldout: the "heldout" rule's settings (ignored by the other rules).
      Measured (float64, largest principal angle to the analytic tangent plane at 1000 held-out
      points, t in [1.7 pi, 4.3 pi]): the rule trades the worst tangent for time.  On the tests'
      swiss roll (1000 samples, 40 RBFs) it stops at 19 alternations with the largest error 64.6 deg
      (median 0.41) against 5.5 deg (0.32) after the default's 100; the full-data fit cut at 19
      alternations has 21.3 deg: the worst tangent
      keeps improving long after the held-out residual levels off (the gauge between centres is a
      slow mode, see "projected frames" above).  On the sines manifolds of bench_fit_scaling's
      targets the residual still falls by > 0.1% per alternation at 100, so it runs to max_iter.
    chunk: edges per chunk of the streamed edge sums (`skillgeo.manifold.alternation`), a
      multiple of 512: bounds the fit's temporaries at ~restarts * chunk * (D d + f d) numbers
      whatever the number of edges.  Results do not depend on it beyond rounding.
    layout: the array layout of the alternation's edge passes (`skillgeo.manifold.alternation.LAYOUTS`):
      "auto" (default) "restart" on a CPU, "edge" on a GPU; either gives the same fit up to rounding.
    init: "projected" (default): every restart from a random global frame projected on the
      centres' local PCA planes, and where every one of them ends with a vortex (see
      min_frame_condition) restart 0 runs again from the Jacobian frames of an Isomap chart of the
      graph (`skillgeo.manifold.chart`; 32 Dijkstra runs), kept in its place if it has none itself;
      "chart": restart 0 from the chart frames whatever the others do; "synchronized": restart 0
      from the synchronized local PCA frames (`skillgeo.manifold.synchronize`).  Measured (float64, largest held-out tangent error
      >= 1 sample spacing inside, 3000 points, `tests/test_fit_chart.py`), chart / projected only /
      synchronized: torus patch (800 samples, 40 RBFs) 2.7 / 87.5 / 87.5 deg, cylinder wrapped 3/4
      of a turn (600, 20 RBFs) 0.8 / 21.3 / 41.1, swiss roll (1000, 40) 1.2 / 34.8 / 48.7; on all
      three every projected restart has a vortex, so the default runs the chart restart and keeps it.
      The chart is not the first start: on the Nao swing skills its restart ends with a vortex
      (frame condition 0.010 and 0.006) where projected restarts have none (>= 0.37), and at
      n = 100,000 (D = 30) it added 13% to the GPU fit.  Where the graph has no chart (a sample the
      landmarks cannot reach) "chart" starts every restart projected.
    min_frame_condition: the restarts whose frame field degenerates somewhere, smallest
      sigma_min / sigma_max of H over the samples (`skillgeo.manifold.model.frame_condition`,
      `FitDiagnostics.restart_frame_condition`) below it, are kept only when no restart stays above
      it; 0 switches the rule and the chart restart of init "projected" off (the fit before them).
      Measured: restarts with an interior tangent defect on the three manifolds above, and the chart
      restarts of the Nao swings, 0.001-0.020; the kept restarts of nao_walk's four skills >= 0.049;
      bench_fit_gpu's poorly fitted sines manifold (n = 100,000, D = 30, d = 6, residual 0.32), 0.025-0.055
      (3 of 8 restarts above it with one key, all 8 with another): near the threshold, where it costs
      at most one more restart and the chart (13 s at that n on an H200's host).
    """

    lam_eps: float = 1e-3
    lam_align: float = 1e-3
    lam_theta: float = 1e-6
    tol: float = 1e-4
    max_iter: int = 100
    stop: str = "objective"
    tol_tangent: float = 1e-4
    chunk: int = 8192
    init: str = "projected"
    min_frame_condition: float = 0.03
    holdout: float = 0.1
    patience: int = 5
    tol_heldout: float = 1e-3
    layout: str = "auto"


def is_int(v) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def positive_float(v, name: str, *, allow_zero: bool = False) -> float:
    """float(v) if it is a finite real number > 0 (>= 0 with allow_zero), else a ValueError naming it."""
    try:
        x = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a real number, got {type(v).__name__} {v!r}") from None
    if isinstance(v, (bool, np.bool_)) or not np.isfinite(x) or not (x >= 0 if allow_zero else x > 0):
        want = "a finite number >= 0" if allow_zero else "a finite positive number"
        raise ValueError(f"{name}: must be {want}, got {v!r}")
    return x


def validate_options(options, width, width_scale, normalized, store_paths):
    """A ValueError naming the first invalid setting of `fit`'s options and keyword arguments."""
    if not isinstance(options, FitOptions):
        raise ValueError(f"options: expected a FitOptions, got {type(options).__name__}")
    for name in ("lam_eps", "lam_align", "lam_theta", "tol", "tol_tangent"):
        positive_float(getattr(options, name), f"options.{name}", allow_zero=True)
    if not is_int(options.max_iter) or options.max_iter < 1:
        raise ValueError(f"options.max_iter: must be a positive integer, got {options.max_iter!r}")
    if options.init not in ("chart", "projected", "synchronized"):
        raise ValueError(f"options.init: expected 'chart', 'projected' or 'synchronized', got {options.init!r}")
    if options.stop not in ("objective", "tangent", "heldout"):
        raise ValueError(f"options.stop: expected 'objective', 'tangent' or 'heldout', got {options.stop!r}")
    h = positive_float(options.holdout, "options.holdout")
    if h > MAX_HOLDOUT:
        raise ValueError(f"options.holdout: the held-out share of the samples must be in (0, {MAX_HOLDOUT}], got {h!r}")
    if not is_int(options.patience) or options.patience < 1:
        raise ValueError(f"options.patience: must be a positive integer, got {options.patience!r}")
    positive_float(options.tol_heldout, "options.tol_heldout", allow_zero=True)
    if positive_float(options.min_frame_condition, "options.min_frame_condition", allow_zero=True) >= 1.0:
        raise ValueError(f"options.min_frame_condition: a frame condition lies in [0, 1]; expected a value "
                         f"in [0, 1), got {options.min_frame_condition!r}")
    if options.layout not in ("auto", "restart", "edge"):
        raise ValueError(f"options.layout: expected 'auto', 'restart' or 'edge', got {options.layout!r}")
    if not is_int(options.chunk) or options.chunk < 512 or options.chunk % 512:
        raise ValueError(f"options.chunk: must be a positive multiple of 512, got {options.chunk!r}")
    if width is None:
        positive_float(width_scale, "width_scale")
    else:
        positive_float(width, "width")
    if not isinstance(normalized, (bool, np.bool_)):
        raise ValueError(f"normalized: expected True or False, got {normalized!r}")
    if store_paths is not None and not isinstance(store_paths, (bool, np.bool_)):
        raise ValueError(f"store_paths: expected None, True or False, got {store_paths!r}")
