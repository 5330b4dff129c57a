"""``vsc-ros``: tables, simulations, benchmarks, ROS runs and bag analysis from one command."""
from __future__ import annotations

import argparse
import sys

from vsc_ros.cli import analysis, bench, design, run, simulate, studies
from vsc_ros.cli.support import CliError

#: the command group modules, in the order their subcommands appear in ``vsc-ros --help``
COMMAND_GROUPS = (simulate, bench, run, analysis, studies, design)


def build_parser() -> argparse.ArgumentParser:
    """The ``vsc-ros`` parser: each command group module adds its subcommands."""
    parser = argparse.ArgumentParser(prog="vsc-ros", description=__doc__)
    subparsers = parser.add_subparsers(dest="command", required=True)
    for group in COMMAND_GROUPS:
        group.add_commands(subparsers)
    return parser


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv=None) -> int:
    """Parse ``argv`` and run its command; the exit status: the command's, 2 for a user error (one line on
    stderr), 130 when interrupted (Ctrl-C or SIGTERM)."""
    import signal

    parser = build_parser()
    args = parser.parse_args(argv)
    from vsc_ros.scenarios.files import ScenarioError

    # SIGTERM (a service manager, a CI timeout) stops a run as Ctrl-C does: every node, bag closed
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        return args.func(args) or 0
    except (CliError, ScenarioError) as error:
        print(f"vsc-ros {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"vsc-ros {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
