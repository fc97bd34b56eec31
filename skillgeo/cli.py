"""Command line: ``skillgeo run CONFIG.yaml [--out DIR] [--set key=value ...]``.

Every subcommand is a `Command`: a name, a help line, ``configure(parser)`` (adds its arguments)
and ``main(args) -> exit code``.  A new one is one entry in `COMMANDS` (or a `register` call
before `main` runs)::

    def configure_plan(p: argparse.ArgumentParser) -> None:
        p.add_argument("model")

    def plan_main(args: argparse.Namespace) -> int:
        from skillgeo.manifold.io import load
        load(args.model)  # a ValueError here is internal; raise UserError for the user's mistakes
        return 0

    register("plan", "plan a path on a learnt model", configure_plan, plan_main)

All subcommands share one error mapping (`call`), so none catches errors itself:

* `skillgeo.errors.UserError` (a bad config, argument or run folder; `ConfigError`, `RunExists`
  are ones): its message on one stderr line, exit code ``e.exit_code`` (2; 3 for a folder that
  holds another run or is locked);
* argument-parsing errors: one line, exit code 2;
* Ctrl-C / SIGTERM: one line saying what was kept (a run's work folder resumes), exit code
  128 + the signal number;
* any other exception is internal: its full traceback goes to ``error.log`` in the folder the
  failing code recorded (`skillgeo.errors.note_log_folder`: the run's work folder) or to a
  temporary file, and one stderr line names that file; exit code 1.
"""

from __future__ import annotations

import argparse
import signal
import sys
import tempfile
import traceback
from pathlib import Path
from typing import Callable, NamedTuple

from skillgeo.errors import UserError, log_folder, one_line
from skillgeo.skill import commands as skill_cli

__all__ = ["Command", "COMMANDS", "register", "add_command", "build_parser", "call", "main"]

PROG = "skillgeo"


class Command(NamedTuple):
    """A subcommand: ``configure(parser)`` adds its arguments, ``main(args)`` runs it (an exit code)."""

    name: str
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    main: Callable[[argparse.Namespace], int]


class _Parser(argparse.ArgumentParser):
    """argparse with its errors on one line (exit code 2)."""

    def error(self, message: str):
        self.exit(2, f"{PROG}: error: {one_line(message)} (see '{self.prog} --help')\n")


def add_command(sub, name: str, help: str, configure: Callable[[argparse.ArgumentParser], None],
                main: Callable[[argparse.Namespace], int]) -> argparse.ArgumentParser:
    """Add subcommand ``name`` to the subparsers action ``sub``; `main` dispatches to ``main(args)``."""
    p = sub.add_parser(name, help=help, description=help)
    configure(p)
    p.set_defaults(command_main=main)
    return p


def build_parser(commands=None) -> argparse.ArgumentParser:
    """The ``skillgeo`` parser with the subcommands ``commands`` (default: `COMMANDS`)."""
    parser = _Parser(prog=PROG, description="Skill manifolds and geodesic trajectories.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for c in COMMANDS if commands is None else commands:
        add_command(sub, c.name, c.help, c.configure, c.main)
    return parser


def _write_log(exc: BaseException) -> Path:
    """The traceback of ``exc`` in ``<its log folder>/error.log``, else a temporary file; the path."""
    text = "".join(traceback.format_exception(exc))
    folder = log_folder(exc)
    if folder is not None:
        try:
            path = Path(folder) / "error.log"
            path.write_text(text)
            return path
        except OSError:
            pass
    with tempfile.NamedTemporaryFile("w", prefix=f"{PROG}-error-", suffix=".log", delete=False) as fh:
        fh.write(text)
    return Path(fh.name)


def call(fn: Callable[[argparse.Namespace], int], args: argparse.Namespace) -> int:
    """``fn(args)`` under the shared error mapping (module docstring); its exit code."""
    try:
        return int(fn(args) or 0)
    except UserError as e:
        from skillgeo.experiments.config import ConfigError

        kind = "config error" if isinstance(e, ConfigError) else "error"
        print(f"{PROG}: {kind}: {one_line(e)}", file=sys.stderr)
        return int(getattr(e, "exit_code", 2))
    except KeyboardInterrupt as e:
        signum = int(getattr(e, "signum", signal.SIGINT))
        kept = log_folder(e)
        what = f"; the unfinished run is kept in {kept}: run the same command again to resume" if kept else ""
        print(f"{PROG}: interrupted ({signal.Signals(signum).name}){what}", file=sys.stderr)
        return 128 + signum
    except Exception as e:  # internal: the traceback to a file, one line here
        path = _write_log(e)
        msg = one_line(e)
        msg = msg if len(msg) <= 300 else msg[:297] + "..."
        print(f"{PROG}: internal error: {type(e).__name__}: {msg} (full traceback in {path})", file=sys.stderr)
        return 1


# ---- skillgeo run

def _configure_run(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", help="YAML config file (see configs/)")
    p.add_argument("--out", help="run folder (default runs/<name>-<timestamp>); an unfinished run there resumes")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. --set arm3.n_rbf=20 (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")


def _run_main(args: argparse.Namespace) -> int:
    from skillgeo.experiments.config import load_config
    from skillgeo.experiments.runner import run

    cfg = load_config(args.config, args.overrides)
    run(cfg, args.out, progress=not args.no_progress)
    return 0


COMMANDS: list[Command] = [
    Command("run", "run an experiment from a YAML config (re-run into the same --out to resume)", _configure_run,
            _run_main),
    Command("learn", "learn a skill manifold from demonstrations of your robot (MJCF/URDF)", skill_cli.configure_learn,
            skill_cli.learn_main),
    Command("plan", "plan a timed, collision-free motion on a learnt skill", skill_cli.configure_plan,
            skill_cli.plan_main),
    Command("check", "play a trajectory in MuJoCo and check clearances, limits and tracking", skill_cli.configure_check,
            skill_cli.check_main),
]


def register(name: str, help: str, configure: Callable[[argparse.ArgumentParser], None],
             main: Callable[[argparse.Namespace], int]) -> Command:
    """Add a subcommand to `COMMANDS` (a name already there is an error); returns it."""
    if any(c.name == name for c in COMMANDS):
        raise ValueError(f"register: a subcommand {name!r} exists")
    cmd = Command(name, help, configure, main)
    COMMANDS.append(cmd)
    return cmd


def main(argv: list[str] | None = None) -> int:
    """``skillgeo COMMAND ...``: parse ``argv`` and run the subcommand; its exit code."""
    args = build_parser().parse_args(argv)
    from skillgeo.compile_cache import use_compilation_cache

    use_compilation_cache()  # a later command with the same programs reads them from disk
    return call(args.command_main, args)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
