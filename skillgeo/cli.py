"""Command line: `skillgeo run CONFIG.yaml [--out DIR] [--set key=value ...]`."""

from __future__ import annotations

import argparse
import sys

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="skillgeo", description="Skill manifolds and geodesic trajectories.")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("run", help="run an experiment from a YAML config")
    p.add_argument("config", help="YAML config file (see configs/)")
    p.add_argument("--out", help="run folder (default runs/<name>-<timestamp>)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. --set arm3.n_rbf=20 (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    args = parser.parse_args(argv)

    from skillgeo.experiments.config import ConfigError, load_config
    from skillgeo.experiments.runner import RunExists, run

    try:
        cfg = load_config(args.config, args.overrides)
    except (ConfigError, FileNotFoundError) as e:
        print(f"skillgeo: config error: {e}", file=sys.stderr)
        return 2
    try:
        run(cfg, args.out, progress=not args.no_progress)
    except RunExists as e:
        print(f"skillgeo: {e}", file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
