"""Offscreen MuJoCo rendering of planned poses as a PNG strip, skipped with a reason where no GL exists.

``render_strip(xml, qpos_rows, path, ...)`` draws ``R`` rows of ``F`` kinematic frames (``mj_forward``
of each qpos, no simulation) with an optional ball (a translucent sphere added to the scene, not to
the model) and optional marker points (e.g. the planned sole path), and writes one PNG.

MuJoCo picks its GL backend from ``MUJOCO_GL`` when it is imported, and a missing or broken GL
library can abort the process, so every backend is tried in a fresh subprocess
(this file run as a script: it imports only numpy and mujoco), in the order of ``backends`` (default EGL, then OSMesa).
The first that returns a non-blank image wins; where none does, the result is
``{"skipped": "<reason per backend>"}`` and nothing is written: the caller records that and goes on.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["BACKENDS", "render_strip", "side_camera"]

#: Offscreen backends tried in order.
BACKENDS = ("egl", "osmesa")


def side_camera(lookat, distance: float = 0.75, azimuth: float = -90.0, elevation: float = -12.0) -> dict:
    """Free-camera settings looking at ``lookat [3]`` (world); azimuth -90: from +y toward -y."""
    return {"lookat": [float(v) for v in np.asarray(lookat, float)], "distance": float(distance),
            "azimuth": float(azimuth), "elevation": float(elevation)}


def try_backend(backend: str, inp: Path, outp: Path, timeout: float) -> str | None:
    """Render the job file inp to outp with GL backend `backend` in a subprocess (at most timeout s):
    None on success, else the reason it failed (one line)."""
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    try:
        r = subprocess.run([sys.executable, str(Path(__file__).resolve()), str(inp), str(outp)], env=env,
                           capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return f"timed out after {timeout:.0f} s"
    if r.returncode != 0 or not outp.exists():
        lines = [ln.strip() for ln in (r.stderr or "").splitlines() if ln.strip() and not ln.startswith(" ")]
        return (lines[-1] if lines else f"exit status {r.returncode}")[:300]
    return None


def render_strip(xml: str, qpos_rows, path, *, labels=None, ball=None, markers=None, camera=None,
                 width: int = 240, height: int = 200, backends=BACKENDS, timeout: float = 120.0) -> dict:
    """Render ``qpos_rows [R, F, nq]`` (or ``[F, nq]``) offscreen and write a PNG strip to ``path``.

    Args:
      xml: MJCF text of the model.
      labels: ``R`` row titles.  ball: ``[4]`` world centre + radius (drawn, not simulated).
      markers: ``[R, K, 3]`` world points drawn as small dots per row.  camera: :func:`side_camera`
        dict (default: looking at the ball, or at the first frame's base).
      backends: GL backends to try (``MUJOCO_GL`` values), each in a subprocess.

    Returns ``{"file", "backend", "rows", "frames", "seconds"}`` or ``{"skipped": reason}``.
    """
    t0 = time.perf_counter()
    q = np.asarray(qpos_rows, float)
    if q.ndim == 2:
        q = q[None]
    if q.ndim != 3 or not np.all(np.isfinite(q)):
        return {"skipped": f"qpos_rows: expected finite [R, F, nq], got shape {q.shape}"}
    R, F = q.shape[:2]
    labels = [""] * R if labels is None else [str(s) for s in labels]
    b = np.zeros(4) if ball is None else np.asarray(ball, float).reshape(4)
    mk = np.zeros((R, 0, 3)) if markers is None else np.asarray(markers, float).reshape(R, -1, 3)
    if camera is None:
        camera = side_camera(b[:3] if ball is not None else [q[0, 0, 0], q[0, 0, 1], 0.15])
    path = Path(path)
    reasons = {}
    with tempfile.TemporaryDirectory() as tmp:
        inp, outp = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(inp, xml=np.asarray(xml), qpos=q, ball=b, has_ball=ball is not None, markers=mk,
                 camera=np.asarray([*camera["lookat"], camera["distance"], camera["azimuth"], camera["elevation"]]),
                 size=np.asarray([width, height]))
        for be in backends:
            why = try_backend(be, inp, outp, timeout)
            if why is None:
                imgs = np.load(outp)["images"]
                _write_strip(path, imgs, labels)
                return {"file": path.name, "backend": be, "rows": R, "frames": F,
                        "seconds": time.perf_counter() - t0}
            reasons[be] = why
    return {"skipped": "no offscreen GL context: " + "; ".join(f"{k}: {v}" for k, v in reasons.items()),
            "seconds": time.perf_counter() - t0}


def _write_strip(path: Path, imgs: np.ndarray, labels) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    R, F, H, W = imgs.shape[:4]
    fig, axes = plt.subplots(R, F, figsize=(F * W / 100, R * (H / 100 + 0.3)), squeeze=False)
    for r in range(R):
        for f in range(F):
            ax = axes[r, f]
            ax.imshow(imgs[r, f])
            ax.set_axis_off()
            if f == 0 and labels[r]:
                ax.set_title(labels[r], fontsize=8, loc="left")
    fig.tight_layout(pad=0.2)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _worker(inp: str, outp: str) -> None:
    """Subprocess body: render every frame with the backend named by MUJOCO_GL."""
    import mujoco

    z = np.load(inp)
    m = mujoco.MjModel.from_xml_string(str(z["xml"]))
    W, H = (int(v) for v in z["size"])
    m.vis.global_.offwidth, m.vis.global_.offheight = max(W, m.vis.global_.offwidth), max(H, m.vis.global_.offheight)
    cam = mujoco.MjvCamera()
    c = z["camera"]
    cam.lookat[:], cam.distance, cam.azimuth, cam.elevation = c[:3], c[3], c[4], c[5]
    d = mujoco.MjData(m)
    r = mujoco.Renderer(m, H, W)
    q, ball, mk = z["qpos"], z["ball"], z["markers"]
    out = np.zeros(q.shape[:2] + (H, W, 3), np.uint8)
    try:
        for i in range(q.shape[0]):
            for j in range(q.shape[1]):
                d.qpos[:] = q[i, j]
                mujoco.mj_forward(m, d)
                r.update_scene(d, camera=cam)
                extra = [(ball[:3], ball[3], (0.9, 0.2, 0.2, 0.55))] if bool(z["has_ball"]) else []
                extra += [(p, 0.004, (0.1, 0.3, 0.9, 1.0)) for p in mk[i]]
                for pos, rad, rgba in extra:
                    scn = r.scene
                    if scn.ngeom >= scn.maxgeom:
                        break
                    mujoco.mjv_initGeom(scn.geoms[scn.ngeom], int(mujoco.mjtGeom.mjGEOM_SPHERE),
                                        np.array([rad, 0.0, 0.0]), np.asarray(pos, float), np.eye(3).ravel(),
                                        np.asarray(rgba, np.float32))
                    scn.ngeom += 1
                out[i, j] = r.render()
    finally:
        r.close()
    if not out.any() or out.reshape(-1, 3).std(0).max() == 0:
        raise RuntimeError("blank image (the GL context rendered nothing)")
    np.savez(outp, images=out)


if __name__ == "__main__":
    _worker(sys.argv[1], sys.argv[2])
