"""``vsc-ros``: tables, simulations, benchmarks, ROS runs and bag analysis from one command."""
from __future__ import annotations

import argparse
import sys

import importlib

from vsc_ros.cli.support import CliError

#: the command group modules (``vsc_ros.cli.<name>``), in the order their subcommands appear in ``vsc-ros --help``;
#: imported by :func:`build_parser`, so that a contradiction among the registered laws they read
#: (:class:`~vsc_ros.core.control.registry.RegistryError`) is one line, not an import traceback
COMMAND_GROUPS = ("simulate", "bench", "run", "analysis", "studies", "design")


def build_parser() -> argparse.ArgumentParser:
    """The ``vsc-ros`` parser: each command group module adds its subcommands."""
    parser = argparse.ArgumentParser(prog="vsc-ros", description=__doc__)
    subparsers = parser.add_subparsers(dest="command", required=True)
    for group in COMMAND_GROUPS:
        importlib.import_module(f"vsc_ros.cli.{group}").add_commands(subparsers)
    return parser


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv=None) -> int:
    """Parse ``argv`` and run its command; the exit status: the command's, 2 for a user error (one line on
    stderr), 130 when interrupted (Ctrl-C or SIGTERM), also while the command's modules are still imported."""
    import signal

    try:
        # SIGTERM (a service manager, a CI timeout) stops a run as Ctrl-C does: every node, bag closed. First
        # thing: the imports below take a second, and an interrupt then is an interrupt too, not a traceback
        signal.signal(signal.SIGTERM, _interrupt)
        return _main(argv)
    except KeyboardInterrupt:
        print("vsc-ros: interrupted", file=sys.stderr)
        return 130


def _main(argv) -> int:
    from vsc_ros.core.control.registry import RegistryError

    try:   # the schema takes the registered laws' parameters when first imported (the parser imports it)
        parser = build_parser()
        from vsc_ros.core.output_files import OutputError
        from vsc_ros.scenarios.files import ScenarioError
    except RegistryError as error:
        print(f"vsc-ros: error: {error}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    try:
        return args.func(args) or 0
    except (CliError, ScenarioError, RegistryError, OutputError) as error:
        print(f"vsc-ros {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"vsc-ros {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    raise SystemExit(main())
