"""``vsc-ros table``, ``simulate``, ``params`` and ``sweep``: the ROS-free commands on one scenario.

``add_commands(subparsers)`` registers them on the ``vsc-ros`` parser; ``cmd_*`` run them.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

from vsc_ros.cli.support import CliError, atomic_output, check_output_file, format_summary, write_or_print


# --- vsc-ros table ------------------------------------------------------------------------------
def _table_scenario(args):
    """The parameters and nominal model of ``--arm``'s TVSC scenario with the ``--c``, ``--velocity`` and
    ``--step-deg`` overrides."""
    from vsc_ros import scenarios

    params = scenarios.load(f"tvsc_{args.arm}")
    model = scenarios.build_arm(params, nominal=True)
    overrides = []
    if args.c:
        overrides.append(f"sliding_mode.c={list(args.c)}")
    if args.velocity:
        overrides.append(f"table.mean_velocity={list(args.velocity)}")
    if args.step_deg is not None:
        overrides.append(f"table.step_deg={args.step_deg}")
    return scenarios.apply_overrides(params, overrides), model


def _build_tables(args):
    from vsc_ros import scenarios

    params, model = _table_scenario(args)
    return scenarios.build_tables(params, model)


def _peak_rss_mib(resource) -> float:
    """This process's peak resident memory (MiB): the kernel's ``VmHWM`` of its address space. Not
    ``ru_maxrss``: Linux keeps that across ``execve``, so a process forked from a big one (a test run, a
    notebook) reports its parent's size."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024   # kB
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024   # Linux: KiB


def _table_stats(args) -> int:
    """``vsc-ros table --stats``: the default tables of ``--arm`` built afresh (time, the process's peak memory),
    then again from the cache, and their look-up error on the nominal arm."""
    import resource
    import time
    import warnings

    from vsc_ros.core.control.table_joints import lookup_accuracy
    from vsc_ros.core.control.tvsc import tables_from_parameters
    from vsc_ros.scenarios import ScenarioError

    params, model = _table_scenario(args)
    before = _peak_rss_mib(resource)
    try:
        tables = tables_from_parameters(params, model, read_cache=False)
        peak = _peak_rss_mib(resource)
        start = time.perf_counter()
        again = tables_from_parameters(params, model)
        second = time.perf_counter() - start
    except ValueError as error:
        raise ScenarioError(str(error)) from None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # states outside a grid that does not wrap: answered from its edge
        interpolation = params.get("table.interpolation", "nearest")
        accuracy = lookup_accuracy(tables, model, interpolation)
        on_path = lookup_accuracy(tables, model, interpolation, states=_reference_states(params, model.n_joints))
    info = tables.build_info
    stats = {"arm": args.arm, **info, "build_s": info["seconds"], "peak_rss_mib": peak,
             "rss_before_build_mib": before, "second_run": again.build_info["origin"], "second_run_s": second,
             **accuracy, "on_reference": on_path}
    if args.format == "json":
        print(json.dumps(stats))
        return 0
    left = ", ".join(f"{name} {100 * share:.2g}%" for name, share in (info["left_out"] or {}).items())
    print(f"tvsc_{args.arm} tables: {info['cells']:,} cells over {', '.join(info['joints'])} (steps "
          f"{', '.join(f'{s:g}' for s in info['steps_deg'])} deg)"
          + (f"; from the model, left out (change of mu*, tau*): {left}" if info["from_model"] else ""))
    print(f"build {info['seconds']:.2f} s, peak memory {peak:.0f} MiB (process RSS; {before:.0f} MiB before the "
          f"build); second run: {again.build_info['origin']} in {second:.3f} s")
    print(f"look-up ({accuracy['interpolation']}) at {accuracy['samples']} random states of the nominal arm: "
          f"worst |mu^ - M| {accuracy['mu_error_max']:.3g} kg m^2 ({100 * accuracy['mu_error_relative']:.2g}% of the "
          f"largest entry), worst |tau~ - tau*| {accuracy['tau_error_max']:.3g} N m; eps of (11) "
          f"{accuracy['epsilon_11']:.3g}" + (" (> 0: (11) holds there)" if accuracy["epsilon_11"] > 0
                                             else " (<= 0: (11) fails at some state)"))
    print(f"on the scenario's reference path ({on_path['samples']} states): worst |mu^ - M| "
          f"{on_path['mu_error_max']:.3g} kg m^2, eps of (11) {on_path['epsilon_11']:.3g}")
    return 0


def _reference_states(params: dict, n: int):
    """The scenario's reference angles every 10 ms over its duration (where its arm goes)."""
    import numpy as np

    from vsc_ros import scenarios

    reference = scenarios.build_reference(params, n)
    return np.array([reference(t)[0] for t in np.arange(0.0, params["duration"], 0.01)])


def cmd_table(args) -> int:
    from vsc_ros.core.control.tables import TorqueTables

    if args.stats:
        return _table_stats(args)
    if args.robust:          # the LP tables over a box (vsc_ros.studies.design_lp)
        from vsc_ros.cli.design_tables import cmd_robust_table
        if args.load:
            raise CliError("--robust builds tables; --load shows saved ones: give one of them")
        return cmd_robust_table(args, _table_scenario(args)[0])
    if args.vary:
        raise CliError("--vary is the box of --robust: give --robust too")
    out = check_output_file(args.out, "--out") if args.out else None
    if args.load:
        try:
            tables = TorqueTables.load(args.load)
        except ValueError as error:
            raise CliError(str(error)) from None
    else:
        tables = _build_tables(args)
    if out and out.suffix == ".npz":
        with atomic_output(out, "wb", "--out") as handle:
            tables.save(handle)
        print(f"tables saved to {args.out}")
        return 0
    text = {"text": tables.to_text, "csv": tables.to_csv, "json": tables.to_json}[args.format]()
    write_or_print(text, out or None, args.out)
    return 0


# --- vsc-ros simulate ---------------------------------------------------------------------------
def write_csv(path, result) -> None:
    """One row per control sample: t, q.<joint>, q_ref.<joint>, effort.<joint>, sigma.<joint>."""
    names = result.joint_names
    columns = [("q", result.q), ("q_ref", result.q_ref), ("effort", result.effort)]
    if "sliding_surface" in result.signals:
        columns.append(("sigma", result.signals["sliding_surface"]))
    with atomic_output(Path(path), "w", "--csv", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["t"] + [f"{label}.{j}" for label, _ in columns for j in names])
        for k, t in enumerate(result.t):
            writer.writerow([f"{t:.6f}"] + [repr(float(data[k, i])) for _, data in columns
                                             for i in range(len(names))])


def _tables_text(info: dict | None) -> str:
    """The title's note of the TVSC tables: where they came from, in how long, over which joints."""
    if not info:
        return ""
    how = {"built": "built", "cache": "from the cache", "file": "from table.file"}[info["origin"]]
    chosen = " (found from the model)" if info["from_model"] else ""
    return (f"; TVSC tables {how} in {info['seconds']:.2f} s: {info['cells']:,} cells over "
            f"{', '.join(info['joints'])}{chosen}")


def cmd_simulate(args) -> int:
    import time

    from vsc_ros import scenarios
    from vsc_ros.analysis.metrics import result_metrics
    from vsc_ros.core.limits import limit_lines
    from vsc_ros.scenarios.limits import run_limit_report

    params = scenarios.apply_overrides(scenarios.load(args.scenario), args.set)
    if args.duration is not None:
        params = scenarios.apply_overrides(params, [f"duration={args.duration}"])
    scenario = scenarios.build(params)
    csv_path = check_output_file(args.csv, "--csv") if args.csv else None  # before the simulation
    start = time.perf_counter()
    try:
        result = scenarios.run_simulation(scenario)
    except FloatingPointError as error:
        raise CliError(str(error)) from None
    wall = time.perf_counter() - start
    joints = result_metrics(result)
    limits = run_limit_report(params, result.joint_names, result.t, result.q, result.q_dot, result.effort)
    if csv_path:
        write_csv(csv_path, result)
    tables = getattr(getattr(scenario.controller, "tables", None), "build_info", None)
    if args.json:
        print(json.dumps({"scenario": scenario.name, "joints": joints, "limits": limits, "tables": tables,
                          "simulation_s": wall}))
    else:
        print(format_summary(f"{scenario.name}: {scenario.duration:g} s simulated in {wall:.2f} s "
                             f"({scenario.duration / wall:.1f} simulated s per wall s)" + _tables_text(tables),
                             joints))
        print("\n".join(limit_lines(limits)))
        if args.csv:
            print(f"samples written to {args.csv}")
    return 0


# --- vsc-ros params ----------------------------------------------------------------------------
def cmd_params(args) -> int:
    """A scenario's parameters (with --set applied): a readable list, or a ROS 2 parameter file."""
    from vsc_ros import scenarios
    from vsc_ros.scenarios.schema import PARAMETERS, acting_parameters

    if args.markdown:
        from vsc_ros.cli.parameter_reference import markdown

        print(markdown(), end="")
        return 0
    if not args.scenario:
        raise CliError("params: give a scenario (name or file), or --markdown")
    params = scenarios.apply_overrides(scenarios.load(args.scenario), args.set)
    scenarios.build(params)  # refuse what the nodes would refuse
    if args.yaml:
        import yaml

        from vsc_ros.orchestration.graph import parameter_tree
        print(yaml.safe_dump(parameter_tree(params), sort_keys=False), end="")
        return 0
    acting = acting_parameters(params)
    width = max(len(name) for name in acting)
    for name, (value, default) in acting.items():
        spec = PARAMETERS[name]
        unit = f" ({spec.unit})" if spec.unit else ""
        flags = "".join(f" ({flag})" for flag, on in (("default", default), ("read-only", spec.read_only)) if on)
        print(f"{name:<{width}}  {value!s:<40} {spec.description}{unit}{flags}")
    return 0


# --- vsc-ros sweep -----------------------------------------------------------------------------
def cmd_sweep(args) -> int:
    from vsc_ros.cli.studies import engine_from
    from vsc_ros.studies.engine import EngineError
    from vsc_ros.studies.sweep import format_sweep, parse_variations, sweep

    try:
        variations = parse_variations(args.vary)
        with engine_from(args, tasks=math.prod(len(values) for values in variations.values())) as engine:
            rows = sweep(args.scenario, variations, args.set, args.duration, engine)
    except (FloatingPointError, EngineError) as error:
        raise CliError(str(error)) from None
    print(json.dumps({"scenario": args.scenario, "runs": rows}) if args.json else format_sweep(args.scenario, rows))
    return 0


# --- parsers ------------------------------------------------------------------------------------
def _add_table(subparsers) -> None:
    table = subparsers.add_parser("table", help="build and print the TVSC look-up tables (paper 000 Tables 1-2)")
    from vsc_ros.scenarios.files import scenario_names

    arms = [name[len("tvsc_"):] for name in scenario_names() if name.startswith("tvsc_")]
    table.add_argument("--arm", default="two_link", choices=arms, help="the arm of scenario tvsc_ARM")
    table.add_argument("--stats", action="store_true", help="build the tables afresh: build time, peak memory, the "
                       "second (cached) run's time, look-up error and eps of paper 000's (11) on the nominal arm")
    table.add_argument("--c", type=float, nargs="+", help="sliding-surface slopes (default: the scenario's)")
    table.add_argument("--velocity", type=float, nargs="+", help="mean joint velocity (rad/s), default pi/2")
    table.add_argument("--step-deg", type=float, help="grid step (deg), default 10")
    table.add_argument("--format", default="text", choices=("text", "csv", "json"))
    table.add_argument("--out", help="write to FILE (.npz: binary tables for table.file)")
    table.add_argument("--load", metavar="NPZ", help="show tables saved with --out FILE.npz")
    from vsc_ros.cli.design_tables import add_table_options
    add_table_options(table)
    table.set_defaults(func=cmd_table)


def _add_simulate(subparsers) -> None:
    simulate = subparsers.add_parser("simulate", help="ROS-free simulation of a scenario")
    simulate.add_argument("scenario", help="scenario name (config/NAME.yaml) or a YAML file")
    simulate.add_argument("--duration", type=float, help="seconds (default: the scenario's)")
    simulate.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                          help="override a parameter, e.g. beta=60 or switching_function=sign")
    simulate.add_argument("--csv", help="write one row per control sample to FILE")
    simulate.add_argument("--json", action="store_true", help="print metrics as JSON")
    simulate.set_defaults(func=cmd_simulate)


def _add_params(subparsers) -> None:
    params = subparsers.add_parser("params", help="a scenario's parameters, or a ROS 2 parameter file of them")
    params.add_argument("scenario", nargs="?", help="scenario name or file (not with --markdown)")
    params.add_argument("--markdown", action="store_true",
                        help="print the reference of every parameter (docs/parameters.md) instead")
    params.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="override a parameter")
    params.add_argument("--yaml", action="store_true",
                        help="print a parameter file for --ros-args --params-file (with the overrides)")
    params.set_defaults(func=cmd_params)


def _add_sweep(subparsers) -> None:
    from vsc_ros.cli.studies import add_engine_options

    sweep = subparsers.add_parser("sweep", help="ROS-free simulations over a grid of parameter values")
    sweep.add_argument("scenario")
    sweep.add_argument("--vary", action="append", default=[], metavar="NAME=VALUE", required=True,
                       help="one value of a swept parameter; repeat NAME for more values (grid = product)")
    sweep.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="fixed override")
    sweep.add_argument("--duration", type=float)
    sweep.add_argument("--json", action="store_true")
    add_engine_options(sweep)
    sweep.set_defaults(func=cmd_sweep)


def add_commands(subparsers) -> None:
    """Register ``table``, ``simulate``, ``params`` and ``sweep`` on the ``vsc-ros`` subparsers."""
    for add in (_add_table, _add_simulate, _add_params, _add_sweep):
        add(subparsers)
