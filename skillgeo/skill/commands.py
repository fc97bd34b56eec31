"""`skillgeo learn / plan / check`: argument parsing over `skillgeo.skill.workflow` (registered in
`skillgeo.cli.COMMANDS`).

Exit codes: 0 success; 2 a user error (bad file, argument, robot mismatch); 4 `plan`: the request is
infeasible (goal off the skill, start in collision, via point unreachable, a certificate fails),
with the reason on one line; 5 `check`: a limit is violated; 1 an internal error (the traceback is
logged, see `skillgeo.cli`).  All three compute in float64.
"""

from __future__ import annotations

import argparse
import sys

from skillgeo.errors import UserError

__all__ = ["configure_learn", "learn_main", "configure_plan", "plan_main", "configure_check", "check_main",
           "parse_vector", "INFEASIBLE", "VIOLATED"]

INFEASIBLE = 4
VIOLATED = 5


class Infeasible(UserError):
    exit_code = INFEASIBLE


def parse_vector(text: str, name: str, sizes=None) -> tuple[float, ...]:
    """Comma-separated floats ("0.1,0.2,0.3"); UserError naming `name` unless finite and of a size in `sizes`."""
    try:
        v = tuple(float(x) for x in text.replace(" ", "").strip("()[]").split(","))
    except ValueError:
        raise UserError(f"{name}: expected comma-separated numbers, got {text!r}") from None
    if not all(abs(x) < float("inf") for x in v):
        raise UserError(f"{name}: values must be finite, got {text!r}")
    if sizes is not None and len(v) not in sizes:
        raise UserError(f"{name}: expected {' or '.join(map(str, sizes))} values, got {len(v)} ({text!r})")
    return v


def _x64():
    import jax

    jax.config.update("jax_enable_x64", True)


def _user_errors(fn):
    """Run fn(); a ValueError (bad input found by the library) becomes a `UserError`."""
    try:
        return fn()
    except UserError:
        raise
    except (ValueError, FileNotFoundError) as e:
        raise UserError(str(e)) from None


def _auto_int(name):
    def parse(v: str):
        if v == "auto":
            return v
        try:
            k = int(v)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected a positive integer or 'auto', got {v!r}") from None
        if k < 1:
            raise argparse.ArgumentTypeError(f"{name}: expected a positive integer or 'auto', got {v!r}")
        return k

    return parse


def configure_learn(p: argparse.ArgumentParser) -> None:
    p.add_argument("demos", help="demonstrations: .npz (qpos, traj, joint_names[, time]) or .csv (traj,<joints>[,time])")
    p.add_argument("--robot", required=True, help="the robot: MJCF .xml or URDF .urdf")
    p.add_argument("--joints", help="comma-separated joint names (default: the demonstrations' columns)")
    p.add_argument("--task-site", help="site or body whose position is the task space (default: the chain's last body)")
    p.add_argument("--task-frame", help="site or body whose frame the task position is expressed in (default: the world; "
                   "e.g. the support sole of a biped)")
    p.add_argument("--restarts", type=int, default=4, help="random restarts of every fit (default 4)")
    p.add_argument("--dim", type=_auto_int("--dim"), default="auto", help="manifold dimension or 'auto' (cross-validated)")
    p.add_argument("--n-rbf", type=_auto_int("--n-rbf"), default="auto", help="number of RBFs or 'auto'")
    p.add_argument("--folds", type=int, default=5, help="trajectory folds of the cross-validation (default 5)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("-o", "--out", required=True, help="the model file MODEL.npz (report and figures beside it)")


def learn_main(args: argparse.Namespace) -> int:
    _x64()
    from skillgeo.skill.learn import LearnOptions
    from skillgeo.skill.workflow import learn_files

    def go():
        opts = LearnOptions(dim=args.dim, n_rbf=args.n_rbf, n_folds=args.folds, seed=args.seed, restarts=args.restarts)
        joints = None if args.joints is None else [j.strip() for j in args.joints.split(",") if j.strip()]
        return learn_files(args.demos, args.robot, args.out, joints=joints, task_site=args.task_site,
                           task_frame=args.task_frame, options=opts,
                           log=lambda m: print(f"[learn] {m}", flush=True))

    rep = _user_errors(go)
    print(f"skillgeo learn: dim {rep['dim']}, {rep['n_rbf']} RBFs on {rep['n_samples']} samples "
          f"({rep['n_trajectories']} trajectories)")
    print(f"  held-out tangent residual {rep['heldout_residual']:.3g} (train {rep['train_residual']:.3g}); held-out "
          f"demos off the manifold: median {rep['heldout_off_manifold_median']:.3g}, max "
          f"{rep['heldout_off_manifold_max']:.3g} (tolerance {rep['manifold_tol']:.3g})")
    print(f"  per-centre residual: median {rep['centre_residual_median']:.3g}, weakest centre "
          f"#{rep['weakest_centre']} {rep['centre_residual_max']:.3g}")
    print(f"  per-centre frame condition (sigma_min/sigma_max of H; near 0: a degenerate frame): median "
          f"{rep['frame_condition_median']:.3g}, weakest centre #{rep['weakest_frame_centre']} "
          f"{rep['frame_condition_min']:.3g}")
    fcs = rep.get("restart_frame_conditions") or []
    if fcs and rep.get("kept_restart", -1) >= 0:
        tau = rep["min_frame_condition"]
        print(f"  restarts without a vortex (frame condition >= {tau:g}): {sum(f >= tau for f in fcs)} of {len(fcs)}; "
              f"kept #{rep['kept_restart']} ({fcs[rep['kept_restart']]:.3g})")
    if rep.get("dim_cv"):
        print(f"  dimension: {rep['dim_cv']['rule']} over {rep['dim_cv']['dims']}: "
              + ", ".join(f"{e:.2g}" for e in rep["dim_cv"]["heldout_error"]))
    print("  wrote " + ", ".join(rep["files"].values()))
    return 0


def _obstacle_args(p):
    p.add_argument("--sphere", action="append", default=[], metavar="X,Y,Z,R", help="a sphere obstacle (repeatable)")
    p.add_argument("--box", action="append", default=[], metavar="X,Y,Z,HX,HY,HZ",
                   help="an axis-aligned box obstacle: centre and half sizes (repeatable)")
    p.add_argument("--margin", type=float, default=0.02, help="clearance of the robot's geometry to obstacles, m (default 0.02)")
    p.add_argument("--vmax", help="joint velocity limit(s): one value or one per joint (default: the robot file's)")
    p.add_argument("--amax", help="joint acceleration limit(s): one value or one per joint")


def _obstacles(args):
    return (tuple(parse_vector(s, "--sphere", (4,)) for s in args.sphere),
            tuple(parse_vector(b, "--box", (6,)) for b in args.box))


def configure_plan(p: argparse.ArgumentParser) -> None:
    p.add_argument("model", help="MODEL.npz written by `skillgeo learn`")
    p.add_argument("--robot", required=True, help="the robot file the model was learnt on")
    p.add_argument("--start", help="q1,...,qD or demo:I (row I of the demonstrations)")
    p.add_argument("--goal", help="q1,...,qD (joint space) or x,y,z (task space, reached on the skill)")
    p.add_argument("--via", action="append", default=[], metavar="X,Y,Z", help="a task-space via point, in order (repeatable)")
    _obstacle_args(p)
    p.add_argument("--n-points", type=int, default=40, help="path points (default 40)")
    p.add_argument("--queries", help="a JSON list of queries {start, goal, vias, spheres, boxes}: plan them all into -o DIR")
    p.add_argument("-o", "--out", required=True, help="TRAJ.csv (also .npz, .png, .json), or a folder with --queries")


def _limits(text, name):
    return None if text is None else parse_vector(text, name)


def plan_main(args: argparse.Namespace) -> int:
    _x64()
    from skillgeo.skill.plan import PlanRequest
    from skillgeo.skill.workflow import plan_batch, plan_files

    spheres, boxes = _obstacles(args)
    common = dict(margin=args.margin, vmax=_limits(args.vmax, "--vmax"), amax=_limits(args.amax, "--amax"),
                  n_points=args.n_points)
    if args.queries:
        summary = _user_errors(lambda: plan_batch(args.model, args.robot, args.queries, args.out, **common))
        print(f"skillgeo plan: {summary['success']} of {summary['n']} queries planned -> {args.out}")
        return 0 if summary["success"] == summary["n"] else INFEASIBLE
    if args.start is None or args.goal is None:
        raise UserError("plan: --start and --goal are required (or --queries FILE)")
    start = args.start
    if start.startswith("demo:"):
        try:
            start = int(start[5:])
        except ValueError:
            raise UserError(f"--start: expected demo:I with an integer I, got {args.start!r}") from None
    else:
        start = parse_vector(start, "--start")
    req = PlanRequest(start=start, goal=parse_vector(args.goal, "--goal"),
                      vias=tuple(parse_vector(v, "--via", (3,)) for v in args.via), spheres=spheres, boxes=boxes, **common)
    p, files = _user_errors(lambda: plan_files(args.model, args.robot, req, args.out))
    if not p.ok:
        raise Infeasible(f"plan: infeasible: {p.reason} (certificates in {files['json']})")
    c = p.certificates
    print(f"skillgeo plan: success, {c['n_points']} points, length {c['length']:.4g}, {c['duration_s']:.3f} s; "
          f"off_manifold {c['off_manifold']:.2g} (tol {c['manifold_tol']:.2g}); clearance spheres {c['sphere_clearance']}, "
          f"boxes {c['box_clearance']}, self {c['self_clearance']}")
    if not c.get("optimal", True):
        opt = ", ".join(f"{o:.2g}" for o in c.get("segment_optimality", []))
        print(f"  note: feasible but not certified shortest: segments {', '.join(c['segment_status'])} (optimality {opt})")
    print("  wrote " + ", ".join(files.values()))
    return 0


def configure_check(p: argparse.ArgumentParser) -> None:
    p.add_argument("traj", help="TRAJ.csv (t,<joint names>) or TRAJ.npz written by `skillgeo plan`")
    p.add_argument("--robot", required=True, help="the robot file (MJCF or URDF)")
    _obstacle_args(p)
    p.set_defaults(margin=0.0)
    p.add_argument("--track-tol", type=float, default=0.02, help="largest tracking error allowed (rad or m)")
    p.add_argument("--kinematic", action="store_true", help="set the poses directly (no simulation)")
    p.add_argument("--json", help="report file (default TRAJ.check.json)")


def check_main(args: argparse.Namespace) -> int:
    _x64()
    from skillgeo.skill.workflow import check_files

    spheres, boxes = _obstacles(args)
    rep = _user_errors(lambda: check_files(args.traj, args.robot, spheres=spheres or None, boxes=boxes or None,
                                           margin=args.margin, vmax=_limits(args.vmax, "--vmax"),
                                           amax=_limits(args.amax, "--amax"), track_tol=args.track_tol,
                                           kinematic=args.kinematic, json_out=args.json))
    print(rep.summary())
    sys.stdout.flush()
    return 0 if rep.ok else VIOLATED
