"""``vsc-ros bench controllers | ros | montecarlo | soak | plant | faults``: benchmarks, with baselines measured in the
same run.

``add_commands(subparsers)`` registers ``bench`` on the ``vsc-ros`` parser; ``cmd_bench`` runs the one
asked for (``bench_controllers``, ``bench_ros``, ``bench_montecarlo``, ``bench_soak``).
"""
from __future__ import annotations

import json
import sys

from vsc_ros.cli.support import DOMAIN_HELP, CliError, add_scheduling_options, scheduling_from_args, warner


def bench_controllers(args) -> int:
    """Per-step cost of each controller on ``--arm``."""
    from vsc_ros.bench.controllers import benchmark_controllers, format_controller_table

    report = benchmark_controllers(args.arm, samples=args.samples, rounds=args.rounds)
    print(json.dumps(report) if args.json else format_controller_table(report))
    return 0


def bench_ros(args) -> int:
    """The ROS graph's timing next to a bare rclpy ping-pong measured in the same invocation."""
    from vsc_ros.bench.load import busy_loops
    from vsc_ros.bench.ros import bench_ros as measure
    from vsc_ros.bench.ros import format_bench_ros
    from vsc_ros.orchestration import bringup
    from vsc_ros.orchestration import domain as ros_domain

    rates = _rates(args.rates, _duration(args))
    say = None if args.json else lambda text: print(f"  running: {text}", file=sys.stderr)
    repeat = _repeat(args, 1)
    if args.manager:   # the one-thread manager's entries alone
        from vsc_ros.bench.manager import bench_manager, format_bench_manager

        try:
            with ros_domain.reserved_domain(args.domain_id, environ={}, warn=warner("bench")) as domain, \
                    busy_loops(args.load, limit_s=10 * _duration(args) * repeat + 600):
                report = bench_manager(_duration(args), domain, progress=say, repeat=repeat)
                report["load"] = args.load
        except (ros_domain.DomainError, bringup.RunError) as error:
            raise CliError(str(error)) from None
        print(json.dumps(report) if args.json else format_bench_manager(report))
        return 0
    try:
        report = measure(_duration(args), samples=args.samples, rates=rates, domain_id=args.domain_id,
                         progress=None if args.json else lambda text: print(f"  running: {text}", file=sys.stderr),
                         warn=warner("bench"), repeat=repeat, realtime_only=args.realtime_only,
                         scheduling=scheduling_from_args(args), load=args.load,
                         recorder_parameters=(None if args.recorder_take_interval is None
                                              else {"take_interval": args.recorder_take_interval}))
    except (ros_domain.DomainError, bringup.RunError) as error:
        raise CliError(str(error)) from None
    print(json.dumps(report) if args.json else format_bench_ros(report))
    return 0


def _load(text: str) -> int:
    """--load N: 0-64 busy loops."""
    import argparse

    if not text.isdigit() or int(text) > 64:
        raise argparse.ArgumentTypeError(f"{text!r}: give a whole number of busy loops, 0-64")
    return int(text)


def _repeat(args, default: int) -> int:
    """--repeat (``default`` unless given), CliError below 1."""
    repeat = default if args.repeat is None else args.repeat
    if repeat < 1:
        raise CliError(f"--repeat must be >= 1 (runs per entry), got {repeat}")
    return repeat


def _take_interval(text: str) -> float:
    """--recorder-take-interval: seconds in the recorder parameter's range (0 to 0.5)."""
    import argparse
    import math

    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (math.isfinite(value) and 0.0 <= value <= 0.5):
        raise argparse.ArgumentTypeError(f"{text!r}: the recorder's take_interval is 0 to 0.5 s")
    return value


def _duration(args) -> float:
    """--duration of ``bench ros`` and ``bench soak`` (10 s unless given)."""
    return 10.0 if args.duration is None else args.duration


def _rates(text: str | None, duration: float) -> list[float]:
    """The --rates of ``bench ros``, each checked before any run as the scenario checks its period: a
    positive number whose period the schema takes and that divides ``duration`` (CliError otherwise)."""
    import math

    from vsc_ros import scenarios

    rates = []
    for item in (text or "").split(","):
        if not item.strip():
            continue
        try:
            rate = float(item)
        except ValueError:
            raise CliError(f"--rates {text!r}: {item.strip()!r} is not a number (Hz)") from None
        if not (math.isfinite(rate) and rate > 0):
            raise CliError(f"--rates {text!r}: a rate must be a finite number > 0 Hz, got {item.strip()}")
        try:
            scenarios.sample_count(scenarios.apply_overrides(
                scenarios.load("tvsc_two_link"), [f"duration={duration!r}", f"control_period={1.0 / rate!r}"]))
        except (ValueError, scenarios.ScenarioError) as error:
            raise CliError(f"--rates {text!r}: {rate:g} Hz: {error}") from None
        rates.append(rate)
    return rates


def bench_montecarlo(args) -> int:
    """Study throughput on Dask next to a one-at-a-time loop."""
    import math

    from vsc_ros.bench.controllers import MONTECARLO_CASES, benchmark_montecarlo, format_montecarlo_table
    from vsc_ros.studies.engine import EngineError, check_workers
    from vsc_ros.studies.montecarlo import StudyError, check_study_size

    if not (math.isfinite(args.scale) and args.scale > 0):
        raise CliError(f"--scale must be a finite number > 0, got {args.scale}")
    samples = [max(1, int(case[0] * args.scale)) for case in MONTECARLO_CASES.values()]
    try:   # the studies' sizes and the workers, as montecarlo checks them, before any cluster starts
        check_study_size(max(samples), len(samples), "a smaller --scale")
        check_workers(args.workers, min(samples))
    except (StudyError, EngineError) as error:
        raise CliError(str(error)) from None
    report = benchmark_montecarlo(args.workers, args.scale)
    print(json.dumps(report) if args.json else format_montecarlo_table(report))
    return 0


def bench_soak(args) -> int:
    """A long realtime run, recorded; exit 1 when it went beyond the limits."""
    from vsc_ros.bench.soak import format_soak, soak
    from vsc_ros.orchestration import bringup

    try:
        report = soak(_duration(args), out=args.out, max_bag_duration=args.max_bag_duration,
                      max_bag_size=args.max_bag_size, domain_id=args.domain_id)
    except bringup.RunError as error:
        raise CliError(str(error)) from None
    print(json.dumps(report) if args.json else format_soak(report))
    return 0 if report["within_limits"] else 1


def bench_plant(args) -> int:
    """The two plant engines on every arm MuJoCo takes: agreement and step cost."""
    from vsc_ros.bench.plant import benchmark_plant, format_plant_table

    report = benchmark_plant(rounds=min(args.rounds, 3))
    print(json.dumps(report) if args.json else format_plant_table(report))
    return 0


def _choices(text: str, known, what: str) -> tuple:
    chosen = tuple(item.strip() for item in text.split(",") if item.strip())
    unknown = [item for item in chosen if item not in known]
    if unknown or not chosen:
        raise CliError(f"--{what} {text!r}: {', '.join(unknown) or 'none given'} (one or more of: {', '.join(known)})")
    return chosen


def bench_faults(args) -> int:
    """Faults (controller kill / stop, trajectory kill) per recovery mode (respawn + brake, standby)."""
    from vsc_ros.bench.faults import FAULTS, MODES, format_bench_faults
    from vsc_ros.bench.faults import bench_faults as measure
    from vsc_ros.orchestration import bringup

    repeat = _repeat(args, 5)
    duration = 8.0 if args.duration is None else args.duration
    if not duration >= 2.5:
        raise CliError(f"--duration must be >= 2.5 s (the fault comes at 1-2 s), got {duration}")
    faults = _choices(args.faults, FAULTS, "faults")
    modes = _choices(args.modes, tuple(MODES), "modes")
    say = None if args.json else lambda text: print(f"  running: {text}", file=sys.stderr)
    try:
        report = measure(repeat, duration, faults, modes, seed=args.seed, progress=say, keep=args.out,
                         scheduling=scheduling_from_args(args))
    except bringup.RunError as error:
        raise CliError(str(error)) from None
    print(json.dumps(report) if args.json else format_bench_faults(report))
    return 0


BENCHMARKS = {"controllers": bench_controllers, "ros": bench_ros, "montecarlo": bench_montecarlo, "soak": bench_soak,
              "plant": bench_plant, "faults": bench_faults}


def cmd_bench(args) -> int:
    return BENCHMARKS[args.what](args)


def add_commands(subparsers) -> None:
    """Register ``bench`` on the ``vsc-ros`` subparsers."""
    bench = subparsers.add_parser("bench", help="benchmarks, with baselines measured in the same run")
    bench.add_argument("what", choices=tuple(BENCHMARKS),
                       help="controllers: per-step cost; ros: real-time loop vs bare ping-pong, lockstep speed; "
                            "montecarlo: study throughput on Dask vs a one-at-a-time loop; soak: a long realtime "
                            "run, recorded: RSS per node, published vs recorded, deadline misses (exit 1 "
                            "if RSS grew by more than 10 MB or a message was lost); plant: the rk4 and mujoco "
                            "engines: agreement (fall, closed loop) and step cost per arm; faults: controller kill / "
                            "stop and trajectory kill per recovery mode (respawn + brake, standby), from the bags")
    bench.add_argument("--workers", type=int, help="montecarlo: workers (default: the machine's cores)")
    bench.add_argument("--scale", type=float, default=1.0, help="montecarlo: study size factor")
    bench.add_argument("--duration", type=float, default=None,
                       help="ros: seconds per run (10); soak: seconds (10); faults: seconds per run (8)")
    bench.add_argument("--out", help="soak: keep the bag in this directory; faults: keep every run's bag under it "
                                     "(default: a temporary one)")
    bench.add_argument("--repeat", type=int, help="faults: runs per fault and mode (5); ros (and --manager): runs "
                                                  "per entry, interleaved (1); medians reported")
    bench.add_argument("--faults", default="none,controller_kill,controller_stop,trajectory_kill",
                       help="faults: which, comma-separated (none: the baseline without a fault)")
    bench.add_argument("--modes", default="respawn,standby", help="faults: which recovery modes, comma-separated")
    bench.add_argument("--seed", type=int, help="faults: seed of the fault times")
    bench.add_argument("--max-bag-duration", type=float, default=60.0,
                       help="soak: split the bag every this many seconds (0: never)")
    bench.add_argument("--max-bag-size", type=int, default=0, help="soak: split the bag at this many bytes (0: never)")
    bench.add_argument("--arm", default="two_link", choices=("two_link", "puma560", "ur5", "panda"))
    bench.add_argument("--samples", type=int, default=2000, help="states per round")
    bench.add_argument("--rounds", type=int, default=7, help="interleaved rounds (median reported)")
    bench.add_argument("--rates", default="500,200",
                       help="ros: further control rates (Hz) for the composed graph, comma-separated")
    bench.add_argument("--domain-id", type=int, help=f"ros, soak: ROS_DOMAIN_ID {DOMAIN_HELP}")
    bench.add_argument("--manager", action="store_true",
                       help="ros: only the one-thread vsc_manager (separate recorder, composed recorder, a subscriber "
                            "joining mid-run) next to a bare deadline loop")
    bench.add_argument("--realtime-only", action="store_true",
                       help="ros: only the ping-pongs, the 1 kHz graph and its floors (separate, composed) and "
                            "the lockstep graph (the effort's reference)")
    add_scheduling_options(bench)
    bench.add_argument("--load", type=_load, default=0, metavar="N",
                       help="ros: N busy loops (normal priority) beside every entry, floors included, started and "
                            "stopped by the bench (each ends by itself at the latest 10 durations + 600 s on)")
    bench.add_argument("--recorder-take-interval", type=_take_interval, metavar="S",
                       help="ros: the recorder's take_interval in the realtime graphs (s between batched takes; "
                            "0: a callback per message; default 0.01)")
    bench.add_argument("--json", action="store_true")
    bench.set_defaults(func=cmd_bench)
