"""``vsc-ros``: tables, simulations, benchmarks, ROS runs and bag analysis from one command."""
from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from vsc_ros.cli.support import CliError, atomic_output, check_output_file, format_summary


def _scenarios():
    from vsc_ros import scenarios
    return scenarios


# --- vsc-ros table ------------------------------------------------------------------------------
def cmd_table(args) -> int:
    scenarios = _scenarios()
    from vsc_ros.core.control.tables import TorqueTables

    out = check_output_file(args.out, "--out") if args.out else None
    if args.load:
        try:
            tables = TorqueTables.load(args.load)
        except ValueError as error:
            raise CliError(str(error)) from None
    else:
        params = scenarios.load(f"tvsc_{args.arm}")
        model = scenarios.build_arm(params, nominal=True)
        overrides = []
        if args.c:
            overrides.append(f"sliding_mode.c={list(args.c)}")
        if args.velocity:
            overrides.append(f"table.mean_velocity={list(args.velocity)}")
        if args.step_deg is not None:
            overrides.append(f"table.step_deg={args.step_deg}")
        params = scenarios.apply_overrides(params, overrides)
        tables = scenarios.build_tables(params, model)
    if out and out.suffix == ".npz":
        with atomic_output(out, "wb") as handle:
            tables.save(handle)
        print(f"tables saved to {args.out}")
        return 0
    text = {"text": tables.to_text, "csv": tables.to_csv, "json": tables.to_json}[args.format]()
    if out:
        with atomic_output(out) as handle:
            handle.write(text if text.endswith("\n") else text + "\n")
        print(f"tables written to {args.out}")
    else:
        print(text)
    return 0


# --- vsc-ros simulate ---------------------------------------------------------------------------
def write_csv(path, result) -> None:
    """One row per control sample: t, q.<joint>, q_ref.<joint>, effort.<joint>, sigma.<joint>."""
    names = result.joint_names
    columns = [("q", result.q), ("q_ref", result.q_ref), ("effort", result.effort)]
    if "sliding_surface" in result.signals:
        columns.append(("sigma", result.signals["sliding_surface"]))
    with atomic_output(Path(path), newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["t"] + [f"{label}.{j}" for label, _ in columns for j in names])
        for k, t in enumerate(result.t):
            writer.writerow([f"{t:.6f}"] + [repr(float(data[k, i])) for _, data in columns
                                             for i in range(len(names))])


def cmd_simulate(args) -> int:
    import time

    scenarios = _scenarios()
    from vsc_ros.analysis.metrics import result_metrics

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
    if csv_path:
        write_csv(csv_path, result)
    if args.json:
        print(json.dumps({"scenario": scenario.name, "joints": joints}))
    else:
        print(format_summary(f"{scenario.name}: {scenario.duration:g} s simulated in {wall:.2f} s "
                             f"({scenario.duration / wall:.1f} simulated s per wall s)", joints))
        if args.csv:
            print(f"samples written to {args.csv}")
    return 0


# --- vsc-ros params ----------------------------------------------------------------------------
def cmd_params(args) -> int:
    """A scenario's parameters (with --set applied): a readable list, or a ROS 2 parameter file."""
    from vsc_ros import scenarios
    from vsc_ros.scenarios.schema import PARAMETERS

    params = scenarios.apply_overrides(scenarios.load(args.scenario), args.set)
    scenarios.build(params)  # refuse what the nodes would refuse
    if args.yaml:
        import yaml

        from vsc_ros.orchestration.bringup import parameter_tree
        print(yaml.safe_dump(parameter_tree(params), sort_keys=False), end="")
        return 0
    width = max(len(name) for name in params)
    for name, value in params.items():
        spec = PARAMETERS[name]
        flag = " (read-only)" if spec.read_only else ""
        print(f"{name:<{width}}  {value!s:<40} {spec.description}{flag}")
    return 0


# --- vsc-ros sweep -----------------------------------------------------------------------------
def cmd_sweep(args) -> int:
    from vsc_ros.cli.studies import engine_from
    from vsc_ros.studies.engine import EngineError
    from vsc_ros.studies.sweep import format_sweep, parse_variations, sweep

    try:
        with engine_from(args) as engine:
            rows = sweep(args.scenario, parse_variations(args.vary), args.set, args.duration, engine)
    except (FloatingPointError, EngineError) as error:
        raise CliError(str(error)) from None
    print(json.dumps({"scenario": args.scenario, "runs": rows}) if args.json else format_sweep(args.scenario, rows))
    return 0


# --- vsc-ros bench ------------------------------------------------------------------------------
def cmd_bench(args) -> int:
    if args.what == "ros":
        return bench_ros(args)
    if args.what == "soak":
        from vsc_ros.bench.soak import format_soak, soak
        from vsc_ros.orchestration import bringup

        try:
            report = soak(args.duration, out=args.out, max_bag_duration=args.max_bag_duration,
                          max_bag_size=args.max_bag_size, domain_id=args.domain_id)
        except bringup.RunError as error:
            raise CliError(str(error)) from None
        print(json.dumps(report) if args.json else format_soak(report))
        return 0 if report["within_limits"] else 1
    if args.what == "montecarlo":
        from vsc_ros.bench.controllers import benchmark_montecarlo, format_montecarlo_table

        report = benchmark_montecarlo(args.workers, args.scale)
        print(json.dumps(report) if args.json else format_montecarlo_table(report))
        return 0
    from vsc_ros.bench.controllers import benchmark_controllers, format_controller_table

    report = benchmark_controllers(args.arm, samples=args.samples, rounds=args.rounds)
    print(json.dumps(report) if args.json else format_controller_table(report))
    return 0


def bench_ros(args) -> int:
    """The ROS graph's timing next to a bare rclpy ping-pong measured in the same invocation."""
    from vsc_ros.bench.ros import bench_ros as measure
    from vsc_ros.bench.ros import format_bench_ros
    from vsc_ros.orchestration import bringup
    from vsc_ros.orchestration import domain as ros_domain

    rates = [float(r) for r in args.rates.split(",") if r.strip()] if args.rates else []
    try:
        report = measure(args.duration, samples=args.samples, rates=rates, domain_id=args.domain_id,
                         progress=None if args.json else lambda text: print(f"  running: {text}", file=sys.stderr),
                         warn=_warner("bench"))
    except (ros_domain.DomainError, bringup.RunError) as error:
        raise CliError(str(error)) from None
    print(json.dumps(report) if args.json else format_bench_ros(report))
    return 0


# --- vsc-ros run -------------------------------------------------------------------------------
def cmd_run(args) -> int:
    from vsc_ros.orchestration import bringup

    shown = []

    def progress(now, total):
        if not args.json and total > 3.0:
            print(f"\r  simulated {now:6.2f} / {total:.2f} s", end="", file=sys.stderr, flush=True)
            shown.append(True)

    try:
        outcome = bringup.run(args.scenario, duration=args.duration, mode=args.mode, out=args.out,
                              overrides=args.set, domain_id=args.domain_id, record=not args.no_record,
                              progress=progress, compose=args.compose, warn=_warner("run"),
                              respawn=args.respawn)
    except bringup.RunError as error:
        raise CliError(str(error)) from None
    finally:
        if shown:
            print("", file=sys.stderr)  # end the progress line
    report = {"scenario": outcome.scenario, "joints": [], "layout": "composed" if args.compose else "separate",
              "timing": {**outcome.timing, "cpu_cores": outcome.cpu_cores}, "domain_id": outcome.domain_id,
              "faults": outcome.faults}
    figures = []
    if outcome.bag is not None:
        from vsc_ros.analysis.run_data import load_run

        run_data = load_run(outcome.bag)
        report["joints"] = run_data.metrics()
        report["bag"] = str(outcome.bag)
        report["log_dir"] = str(outcome.log_dir)
        report["counts"] = bringup.count_check(outcome.reports, outcome.restarted_nodes)
        if not args.no_figures:
            from vsc_ros.analysis.figures import write_figures
            figures = write_figures(run_data, outcome.bag / "figures")
    if args.json:
        print(json.dumps(report))
        return 0
    timing = outcome.timing
    latency = timing.get("latency_ms", {})
    title = (f"{outcome.scenario}: ROS {timing.get('mode')} run (domain {outcome.domain_id}), "
             f"{timing.get('steps')} steps in "
             f"{outcome.wall_s:.1f} s wall; deadline misses {timing.get('deadline_miss_ratio', 0):.2%}; "
             f"state-to-command latency p50 {latency.get('p50') or 0:.2f} ms, p99 {latency.get('p99') or 0:.2f} ms")
    if report["joints"]:
        print(format_summary(title, report["joints"]))
    else:
        print(title)
    for line in outcome.fault_lines:
        print(f"fault: {line}")
    if outcome.bag is not None:
        missing = {t: c["published"] - c["recorded"] for t, c in report["counts"].items()
                   if c["recorded"] != c["published"]
                   and not (c.get("published_by_last_process") and c["recorded"] > c["published"])}
        print(f"bag: {outcome.bag}" + (
            f"  (NOT every message recorded: published - recorded = {missing}; the middleware reported "
            f"{ {t: c['lost'] for t, c in report['counts'].items() if c['lost']} } lost)" if missing
            else "  (every published message recorded)") + f"; node logs: {outcome.log_dir}")
    if figures:
        print(f"figures: {outcome.bag / 'figures'} ({len(figures)} PNG)")
    return 0


def _warner(command: str):
    def warn(text: str) -> None:
        print(f"vsc-ros {command}: warning: {text}", file=sys.stderr, flush=True)
    return warn


# --- parser -------------------------------------------------------------------------------------
DOMAIN_HELP = ("0-232, reserved for the run (default: an exported ROS_DOMAIN_ID, else a free one; "
               "refused while another run holds it)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vsc-ros", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    table = sub.add_parser("table", help="build and print the TVSC look-up tables (paper 000 Tables 1-2)")
    table.add_argument("--arm", default="two_link", choices=("two_link", "puma560"))
    table.add_argument("--c", type=float, nargs="+", help="sliding-surface slopes (default: the scenario's)")
    table.add_argument("--velocity", type=float, nargs="+", help="mean joint velocity (rad/s), default pi/2")
    table.add_argument("--step-deg", type=float, help="grid step (deg), default 10")
    table.add_argument("--format", default="text", choices=("text", "csv", "json"))
    table.add_argument("--out", help="write to FILE (.npz: binary tables for table.file)")
    table.add_argument("--load", metavar="NPZ", help="show tables saved with --out FILE.npz")
    table.set_defaults(func=cmd_table)

    simulate = sub.add_parser("simulate", help="ROS-free simulation of a scenario")
    simulate.add_argument("scenario", help="scenario name (config/NAME.yaml) or a YAML file")
    simulate.add_argument("--duration", type=float, help="seconds (default: the scenario's)")
    simulate.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                          help="override a parameter, e.g. beta=60 or switching_function=sign")
    simulate.add_argument("--csv", help="write one row per control sample to FILE")
    simulate.add_argument("--json", action="store_true", help="print metrics as JSON")
    simulate.set_defaults(func=cmd_simulate)

    params = sub.add_parser("params", help="a scenario's parameters, or a ROS 2 parameter file of them")
    params.add_argument("scenario")
    params.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="override a parameter")
    params.add_argument("--yaml", action="store_true",
                        help="print a parameter file for --ros-args --params-file (with the overrides)")
    params.set_defaults(func=cmd_params)

    sweep = sub.add_parser("sweep", help="ROS-free simulations over a grid of parameter values")
    sweep.add_argument("scenario")
    sweep.add_argument("--vary", action="append", default=[], metavar="NAME=VALUE", required=True,
                       help="one value of a swept parameter; repeat NAME for more values (grid = product)")
    sweep.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="fixed override")
    sweep.add_argument("--duration", type=float)
    sweep.add_argument("--json", action="store_true")
    sweep.set_defaults(func=cmd_sweep)

    bench = sub.add_parser("bench", help="benchmarks, with baselines measured in the same run")
    bench.add_argument("what", choices=("controllers", "ros", "montecarlo", "soak"),
                       help="controllers: per-step cost; ros: real-time loop vs bare ping-pong, lockstep speed; "
                            "montecarlo: study throughput on Dask vs a one-at-a-time loop; soak: a long realtime "
                            "run, recorded: RSS per node, published vs recorded, deadline misses (exit 1 "
                            "if RSS grew by more than 10 MB or a message was lost)")
    bench.add_argument("--workers", type=int, help="montecarlo: workers (default: the machine's cores)")
    bench.add_argument("--scale", type=float, default=1.0, help="montecarlo: study size factor")
    bench.add_argument("--duration", type=float, default=10.0, help="ros: seconds per run; soak: seconds")
    bench.add_argument("--out", help="soak: keep the bag in this directory (default: a temporary one)")
    bench.add_argument("--max-bag-duration", type=float, default=60.0,
                       help="soak: split the bag every this many seconds (0: never)")
    bench.add_argument("--max-bag-size", type=int, default=0, help="soak: split the bag at this many bytes (0: never)")
    bench.add_argument("--arm", default="two_link", choices=("two_link", "puma560"))
    bench.add_argument("--samples", type=int, default=2000, help="states per round")
    bench.add_argument("--rounds", type=int, default=7, help="interleaved rounds (median reported)")
    bench.add_argument("--rates", default="500,200",
                       help="ros: further control rates (Hz) for the composed graph, comma-separated")
    bench.add_argument("--domain-id", type=int, help=f"ros, soak: ROS_DOMAIN_ID {DOMAIN_HELP}")
    bench.add_argument("--json", action="store_true")
    bench.set_defaults(func=cmd_bench)

    run = sub.add_parser("run", help="run a scenario through ROS 2 (separate node processes), recorded")
    run.add_argument("scenario", help="scenario name (config/NAME.yaml) or a YAML file")
    run.add_argument("--duration", type=float, help="seconds (default: the scenario's)")
    run.add_argument("--mode", default="lockstep", choices=("lockstep", "realtime"))
    run.add_argument("--out", help="bag directory (default runs/<scenario>-<timestamp>/)")
    run.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="override a parameter")
    run.add_argument("--domain-id", type=int, help=f"ROS_DOMAIN_ID {DOMAIN_HELP}")
    run.add_argument("--no-record", action="store_true", help="do not record (no bag, no metrics)")
    run.add_argument("--no-figures", action="store_true", help="record and analyse, but draw no figures")
    run.add_argument("--json", action="store_true", help="print metrics, timing and bag as JSON")
    run.add_argument("--respawn", action="store_true",
                     help="restart the controller or trajectory node if it dies mid-run (as launch's respawn)")
    run.add_argument("--compose", action="store_true",
                     help="run the nodes composed in one process on one executor (vsc_container)")
    run.set_defaults(func=cmd_run)

    from vsc_ros.cli.analysis import add_commands
    add_commands(sub)
    from vsc_ros.cli.studies import add_engine_options, add_montecarlo_command
    add_engine_options(sweep)
    add_montecarlo_command(sub)
    return parser


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv=None) -> int:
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
