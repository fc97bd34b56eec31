r"""Three-link planar arm, its redundancy-resolution manifold and ground truth.

Paper, section III ("Experiments on a robotic arm"): a planar arm of three
hinge-coupled links of length 1/3 (task space: the plane, joint space: R^3).
Section III-A fixes the redundancy resolution that defines the skill manifold

.. math::

    q^*(x) = \arg\min_q \|w \odot q - q_c\|^2 \quad \text{s.t.}\quad f(q) = x,

with :math:`w = (4, 2, 1)`, :math:`q_c = 0`, and :math:`f` the forward
kinematics. Training data are task points drawn in the upper half disc
(:math:`-1 \le x \le 1`, :math:`0 \le y \le 1`) and mapped through
:math:`q^*`; the manifold is the surface :math:`\{q^*(x)\}` over that half disc.

Contents (one concept per module; everything is re-exported here)
--------
* ``arm``: :class:`PlanarArm`, :func:`fk`, :func:`joint_positions` (JAX; jit/vmap/grad),
  :func:`cost`, float64 numpy kinematics :func:`fk_np`, :func:`kinematics_np`.
* ``redundancy``: :func:`solve_redundancy` (numpy/scipy ground-truth solver),
  :func:`redundancy_jacobian`, and the metrics :func:`manifold_error`, :func:`optimality_gap`.
* ``surface``: :func:`sample_task_points`, :func:`reference_surface` (data, visual trimesh).
* ``true_geodesic``: :func:`true_geodesic_length`, :func:`true_geodesic_lengths` (geodesics on the
  true manifold, independent of any learnt model; result type :class:`TrueGeodesic`).

Conventions
-----------
* Joint angles are relative (``q[i]`` is the angle of link ``i`` w.r.t. link
  ``i-1``; link 0 w.r.t. the +x axis) and are reported in ``(-pi, pi]``.
  The cost is evaluated on these raw values. With the default ``q_c = 0`` this
  representative is exactly the one nearest to the comfort pose, so the
  restricted problem equals the problem over all of R^3. The wrapped cost is a
  minimum of smooth parabolas (a concave kink at ``+-pi``), so a minimiser never
  sits on a wrap boundary except in non-generic ties; all polishing is done on a
  smooth branch and the result is wrapped afterwards. For ``q_c != 0`` the
  ``(-pi, pi]`` convention is kept (cost then depends on the chosen chart).
* Global optimality of :func:`solve_redundancy` is guaranteed (up to the scan
  resolution, then Newton-polished to machine precision) **only for 3 links**;
  other link counts use a multi-start SLSQP local solver.
* Domain margin: task points are drawn with ``|x| <= 0.98 * reach`` by default;
  at ``|x| = reach`` the arm is fully stretched, the Jacobian is singular and
  ``dq*/dx`` blows up like ``(reach - |x|)^{-1/2}``.
* On the x axis (``y = 0``) the mirror symmetry ``q -> -q`` of the cost makes the
  argmin non-unique (``q*`` and ``-q*`` both optimal, apart from the fully
  stretched point). We break the tie by continuity from the open upper half
  plane (limit ``y -> 0+``), so ``q*`` is continuous on the closed half disc.
  Measured on a 1/64 grid (|x| <= 0.98): no branch jump anywhere; the largest
  difference quotient ``||dq*|| / ||dx|| ~ 21`` occurs near ``x = (1/3, 0)``
  (link 3 folded back, ``q3 ~ 3``); it grows only towards full stretch.
* Geodesics: rotating the stretched arm about the base is cheap in joint space
  (only ``q1`` moves), so long geodesics ride the rim ``|x| = R`` of the patch;
  their length therefore depends on the radius margin ``R``.
"""

from skillgeo.robots.planar_arm.arm import (
    TWO_PI, PlanarArm, check_q, check_x, cost, fk, fk_np, joint_positions, kinematics_np, wrap_angles,
)
from skillgeo.robots.planar_arm.redundancy import (
    ift_jacobian, kkt_newton, manifold_error, optimality_gap, redundancy_jacobian, solve_redundancy,
)
from skillgeo.robots.planar_arm.surface import ReferenceSurface, reference_surface, sample_task_points
from skillgeo.robots.planar_arm.true_geodesic import (
    TaskGrid, TrueGeodesic, task_grid, true_geodesic_length, true_geodesic_lengths,
)

__all__ = [
    "PlanarArm", "fk", "joint_positions", "cost", "solve_redundancy", "manifold_error", "optimality_gap",
    "sample_task_points", "reference_surface", "ReferenceSurface", "TrueGeodesic", "true_geodesic_length",
    "true_geodesic_lengths", "redundancy_jacobian", "TaskGrid", "task_grid", "fk_np", "kinematics_np",
    "kkt_newton", "ift_jacobian", "wrap_angles", "check_q", "check_x", "TWO_PI",
]
