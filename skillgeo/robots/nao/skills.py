"""Nao skill manifolds: leg swing and weight shift, per leg (paper section IV-B).

Coordinates.  The manifolds live in the 11 independent leg angles ``q [11]`` (order
:data:`skillgeo.robots.nao.constants.Z_JOINTS`: LHipYawPitch, LHipRoll, ..., LAnkleRoll, RHipRoll, ...,
RAnkleRoll).  The paper works with the 12 leg/hip DoFs; on the Nao (and in ``nao.xml``)
RHipYawPitch is tied to LHipYawPitch, so every demonstration lies in the 11-D hyperplane
``q_LHYP = q_RHYP`` of the 12-D space.  Learning in 12-D would add one coordinate that carries no
information but double-weights the hip yaw-pitch in every distance, tangent and geodesic length,
and leaves the learnt tangent spaces free to tilt out of the hyperplane (an extrapolated
geodesic would then break the mechanical coupling).  The 11-D chart removes both problems
exactly; :func:`leg12` maps back.

Floating base.  The torso pose is not learnt: it follows from the leg angles by placing the
support sole flat (aligned with the world axes) at its floor position (:func:`leg_to_qpos`).  So
every task quantity below is a function of ``q [11]`` alone, computed by the pure-JAX FK of
:mod:`skillgeo.robots.nao.kinematics` with the torso at the origin and re-expressed in the
support-sole frame ``S`` (origin: support sole site; axes: the support sole's):

    p_sw^S(q) = R_sup(q)^T (p_sw(q) - p_sup(q)),   c^S(q) = R_sup(q)^T (c(q) - p_sup(q)).

Skills (``swing_leg`` 0 = left swings, support right; 1 = right swings):

* swing manifold: the phase-0 poses of the stepping data (COM over the support sole, swing sole
  on a sinusoidal arc); graph task space ``p_sw^S`` (the swing-sole position, as the paper's
  Fig. 4 uses the swing-foot position);
* weight-shift manifold: the last swing pose of every trajectory followed by its phase-1 poses
  (both soles flat, COM moving from the support to the new support sole); graph task space
  ``[p_sw^S, c^S_xy]`` (the sole is constant along one weight shift, so the COM carries its
  temporal structure).

Both graphs add temporal neighbours (``traj`` ids) and grow the radius until connected
(:func:`skillgeo.neighborhood_graph`).  Defaults follow section IV-B: dimension 4, 20 RBFs,
500 points from 25 trajectories per manifold (``points_per_phase = 20``).

Dimension selection (:func:`skillgeo.manifold.select.cv_dimension`): K-fold cross-validation over whole trajectories.
For each held-out fold the model is fitted on the other trajectories and scored on the held-out
trajectories' temporal edges ``(x_k, x_{k+1})`` by the relative tangent reconstruction error

    e(d) = sum_e ||(I - P(xbar_e)) Delta_e||^2 / sum_e ||Delta_e||^2     (P: learnt projector)

(the closed form of err_M of section II-B on unseen data).  e(d) falls with d (a larger tangent
space explains more of any difference); on noise-free demonstrations it keeps falling, down to
rounding error at the dimension of the generating parameters (6 for the swings: start and goal
x-y, apex, phase), so "lowest held-out error" always picks the largest d, and the choice needs a
complexity price.  The rule is a penalised score on the log scale of the held-out error,

    score(d) = log10(max(e(d), floor)) + penalty * d,        chosen d = argmin (smallest on ties):

every dimension costs ``penalty`` decades (default 1: an extra dimension must cut the held-out
error at least tenfold, a description-length view: the residual's code length grows with
log e, the model's with its d D f parameters), and errors below ``floor`` (default 1e-6: a
residual of 0.1% of an unseen motion step's norm, below the fit's own training residual) count
as exact, so the last drop to rounding error buys nothing.  Relative error and decades make the
rule scale-free.  (The previous linear score ``e(d) + 0.5 d / D`` priced a dimension at 4.5% of
the squared motion and stopped at d=2 on the default data.)
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

import skillgeo as sg
from skillgeo._jit import jit
from skillgeo.robots.nao import steps as st
from skillgeo.robots.nao.constants import NQ, Z_JOINTS, Z_QPOS_IDX
from skillgeo.robots.nao.kinematics import com_rel, leg_frames, support_frames, swing_sole_rel
from skillgeo.sim.rotations import mat_to_quat

# leg_frames, swing_sole_rel, com_rel live in skillgeo.robots.nao.kinematics (re-exported here: the
# skills' task maps are built from them).
__all__ = [
    "D", "Z_IDX", "SKILLS", "leg_vector", "leg12", "leg_frames", "swing_sole_rel", "com_rel",
    "swing_task", "shift_task", "swing_task_left", "swing_task_right", "shift_task_left",
    "shift_task_right", "leg_to_qpos", "skill_samples", "SkillSet",
    "learn_skill", "learn_skills",
]

#: Manifold ambient dimension (11 independent leg angles).
D = len(Z_JOINTS)
#: qpos addresses [11] of the 11 independent leg angles.
Z_IDX = Z_QPOS_IDX
#: Skill names.
SKILLS = ("swing_left", "swing_right", "shift_left", "shift_right")


def leg_vector(qpos) -> np.ndarray:
    """The 11 independent leg angles ``[..., 11]`` of full qpos ``[..., 33]``."""
    qpos = np.asarray(qpos)
    if qpos.shape[-1] != NQ:
        raise ValueError(f"qpos: expected shape [..., {NQ}], got {qpos.shape}")
    return qpos[..., Z_IDX]


def leg12(q):
    """12 leg angles ``[..., 12]`` in :data:`nao.LEG_JOINTS` order (RHipYawPitch = LHipYawPitch)."""
    q = jnp.asarray(q)
    return jnp.concatenate([q[..., 0:6], q[..., 0:1], q[..., 6:11]], axis=-1)


def swing_task(q, swing_leg):
    """Task of the swing manifold: ``p_sw^S [3]`` (reach target: the step's sole position)."""
    return swing_sole_rel(q, swing_leg)


def shift_task(q, swing_leg):
    """Task of the weight-shift manifold: ``[p_sw^S (3), c^S_xy (2)]`` [5]."""
    return jnp.concatenate([swing_sole_rel(q, swing_leg), com_rel(q, swing_leg)[:2]])


# Hashable module-level task maps for skillgeo.reach (fk is a static jit argument).
swing_task_left = partial(swing_task, swing_leg=0)
swing_task_right = partial(swing_task, swing_leg=1)
shift_task_left = partial(shift_task, swing_leg=0)
shift_task_right = partial(shift_task, swing_leg=1)


def leg_to_qpos(q: jax.Array, swing_leg, support_xy: jax.Array) -> jax.Array:
    """Full MuJoCo qpos ``[33]`` of leg angles ``q [11]``: support sole flat at ``(x, y, 0)``.

    With ``(p_s, R_s)`` the support sole in the torso frame (torso at the origin), the torso
    pose is ``R_t = R_s^T`` (sole axes = world axes) and ``p_t = (x, y, 0) - R_t p_s``.
    Arms and head at :data:`nao.HOLD_POSE`.  Vmap for batches.
    """
    _, _, su_p, su_r, _ = support_frames(q, swing_leg)
    r_t = su_r.T
    p_t = jnp.concatenate([support_xy, jnp.zeros(1, q.dtype)]) - r_t @ su_p
    qpos = st.z_to_qpos(jnp.concatenate([jnp.zeros(6, q.dtype), q]))
    return qpos.at[0:3].set(p_t).at[3:7].set(mat_to_quat(r_t))


# ----------------------------------------------------------------------------------------------
# Training samples and learning


@partial(jit, static_argnames=("swing_leg",))
def _tasks_batch(q, swing_leg):
    return jax.vmap(lambda x: shift_task(x, swing_leg))(q)


def skill_samples(ds, kind: str) -> dict:
    """Samples of one skill from a one-leg :class:`~skillgeo.robots.nao.data.NaoDataset`.

    ``kind``: "swing" (phase-0 poses) or "shift" (last swing pose + phase-1 poses).
    Returns ``X [n, 11]``, ``task [n, 3 | 5]`` (module docstring), ``traj [n]`` (trajectory ids),
    ``swing_leg`` (int).
    """
    if kind not in ("swing", "shift"):
        raise ValueError(f"kind: expected 'swing' or 'shift', got {kind!r}")
    legs = np.unique(ds.swing_leg)
    if len(legs) != 1:
        raise ValueError(f"ds: expected one swing leg, got {legs}")
    leg = int(legs[0])
    ph = np.asarray(ds.phase[0])
    if kind == "swing":
        sel = np.nonzero(ph == 0)[0]
    else:
        sel = np.concatenate([np.nonzero(ph == 0)[0][-1:], np.nonzero(ph == 1)[0]])
    q = leg_vector(ds.qpos[:, sel])  # [n_traj, k, 11]
    n_traj, k = q.shape[:2]
    X = q.reshape(-1, D)
    t = np.asarray(_tasks_batch(jnp.asarray(X), leg))
    task = t[:, :3] if kind == "swing" else t
    traj = np.repeat(np.arange(n_traj), k)
    return dict(X=X, task=task, traj=traj, swing_leg=leg)


@dataclasses.dataclass(frozen=True)
class SkillSet:
    """The four learnt skill manifolds and how they were built.

    ``models``: dict name -> :class:`skillgeo.TangentModel` (names :data:`SKILLS`);
    ``info``: dict name -> {radius, n_edges, n_temporal, n_samples, fit_residual, seconds}.
    """

    models: dict
    info: dict

    def swing(self, leg: int):
        return self.models["swing_left" if leg == 0 else "swing_right"]

    def shift(self, leg: int):
        return self.models["shift_left" if leg == 0 else "shift_right"]


def learn_skill(samples: dict, dim: int = 4, n_rbf: int = 20, *, key, restarts: int = 8):
    """Fit one manifold on ``skill_samples`` output; returns ``(TangentModel, info dict)``."""
    import time

    t0 = time.perf_counter()
    edges, gi = sg.neighborhood_graph(samples["X"], task=samples["task"], traj=samples["traj"],
                                      return_info=True)
    model = sg.fit(samples["X"], edges, dim, n_rbf, key=key, restarts=restarts)
    info = dict(radius=gi.radius, n_edges=int(len(edges)), n_temporal=gi.n_temporal,
                n_samples=int(len(samples["X"])), fit_residual=float(model.diagnostics.residual),
                seconds=time.perf_counter() - t0)
    return model, info, edges


def learn_skills(datasets: dict, dim: int = 4, n_rbf: int = 20, *, key, restarts: int = 8,
                 n_traj: int | None = 25) -> tuple[SkillSet, dict]:
    """Learn the four manifolds from ``{"left": ds, "right": ds}`` (first ``n_traj`` trajectories).

    Returns ``(SkillSet, graphs)`` with ``graphs[name] = (samples, edges)`` for plotting.
    """
    from skillgeo.robots.nao.data import NaoDataset

    if not isinstance(datasets, dict) or set(datasets) != {"left", "right"} \
            or not all(isinstance(v, NaoDataset) for v in datasets.values()):
        raise ValueError("datasets: expected {'left': NaoDataset, 'right': NaoDataset}")
    models, info, graphs = {}, {}, {}
    for i, name in enumerate(SKILLS):
        kind, side = name.split("_")
        ds = datasets[side]
        if n_traj is not None:
            ds = _head(ds, n_traj)
        s = skill_samples(ds, kind)
        m, inf, edges = learn_skill(s, dim, n_rbf, key=jax.random.fold_in(key, i), restarts=restarts)
        models[name], info[name], graphs[name] = m, inf, (s, edges)
    return SkillSet(models, info), graphs


def _head(ds, n):
    from skillgeo.robots.nao.data import NaoDataset

    if ds.n_traj < n:
        raise ValueError(f"datasets: need >= {n} trajectories per leg, got {ds.n_traj}")
    kw = {f.name: getattr(ds, f.name) for f in dataclasses.fields(NaoDataset)}
    for k in ("qpos", "swing_target", "swing_leg", "phase", "residual", "status", "com_target",
              "support_pos", "apex"):
        kw[k] = kw[k][:n]
    return NaoDataset(**kw)
