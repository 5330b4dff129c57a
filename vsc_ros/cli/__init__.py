"""The ``vsc-ros`` command line: the parser and one module per command group.

* :mod:`~vsc_ros.cli.main`: ``build_parser`` (each group module adds its subcommands), ``main()``, signals;
* :mod:`~vsc_ros.cli.simulate`: ``table``, ``simulate``, ``params``, ``sweep`` (ROS-free);
* :mod:`~vsc_ros.cli.run`: ``run`` (a scenario through ROS 2, recorded);
* :mod:`~vsc_ros.cli.bench`: ``bench controllers | ros | montecarlo | soak``;
* :mod:`~vsc_ros.cli.analysis`: ``analyze``, ``compare``, ``bag info | recover``;
* :mod:`~vsc_ros.cli.studies`: ``montecarlo`` and the engine options it shares with ``sweep``;
* :mod:`~vsc_ros.cli.support`: what they share (``CliError``, the metrics table, output files).

Each group module exposes ``add_commands(subparsers)`` and its ``cmd_*`` functions.

Layer: the top one, with :mod:`vsc_ros.bench`. It may import every other package of vsc_ros (most
imports are inside the commands, so ``vsc-ros --help`` stays quick); nothing below it imports it.
"""
