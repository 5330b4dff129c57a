"""``vsc-ros analyze``, ``vsc-ros compare``, ``vsc-ros animate`` and ``vsc-ros bag``: metrics, figures and the
arm's motion from recorded bags alone, and the bags themselves (``bag info``, ``bag recover`` of a bag whose recorder
was killed).

``add_commands(subparsers)`` registers them on the ``vsc-ros`` parser. User errors (missing bag,
not an MCAP file, topics missing, no samples) raise :class:`vsc_ros.cli.support.CliError` (one line, exit 2);
warnings (bag not closed, samples missing on a topic) go to stderr, one line each, and the run is
still analysed.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from vsc_ros.cli.support import degraded_status, periods_text
from vsc_ros.ros.health import DEGRADED_EXIT


def _load(path: str):
    from vsc_ros.analysis.run_data import AnalysisError, load_run
    from vsc_ros.bag.reader import BagError
    from vsc_ros.cli.support import CliError

    try:
        return load_run(path)
    except (BagError, AnalysisError) as error:
        raise CliError(str(error)) from None
    except OSError as error:
        raise CliError(f"cannot read {path}: {error}") from None


def _warn(command: str, run) -> None:
    for warning in run.warnings:
        print(f"vsc-ros {command}: warning: {run.source}: {warning}", file=sys.stderr)


def _recover(path: str, keep_original: bool = False):
    from vsc_ros.bag.reader import BagError
    from vsc_ros.bag.recover import recover_bag
    from vsc_ros.cli.support import CliError

    try:
        return recover_bag(path, keep_original=keep_original)
    except BagError as error:
        raise CliError(str(error)) from None
    except OSError as error:
        raise CliError(f"cannot recover {path}: {error}") from None


def _offer_recovery(args, run) -> bool:
    """For a bag that was not closed: recover it with ``--recover``, or when asked on a terminal."""
    if run.closed:
        return False
    if not args.recover:
        hint = (f"`vsc-ros bag recover {args.bag}` (or `vsc-ros analyze --recover`) rewrites it as a closed "
                f"bag that rosbags and ros2 bag read, keeping every message read here")
        if not (sys.stdin.isatty() and sys.stderr.isatty()):
            print(f"vsc-ros analyze: note: {hint}", file=sys.stderr)
            return False
        print(f"vsc-ros analyze: {hint}. Recover it now? [y/N] ", end="", file=sys.stderr, flush=True)
        if sys.stdin.readline().strip().lower() not in ("y", "yes"):
            return False
    print(f"vsc-ros analyze: {_recover(args.bag).summary()}", file=sys.stderr)
    return True


def cmd_analyze(args) -> int:
    from vsc_ros.analysis.run_data import default_figures_dir
    from vsc_ros.cli.support import CliError, format_summary
    from vsc_ros.core.limits import limit_lines
    from vsc_ros.scenarios.limits import run_limit_report

    run = _load(args.bag)
    _warn("analyze", run)
    if _offer_recovery(args, run):
        run = _load(args.bag)
    try:
        joints = run.metrics()
    except ValueError as error:
        raise CliError(f"{args.bag}: {error}") from None
    figures = []
    if not args.no_figures:
        from vsc_ros.analysis.figures import write_figures

        out = Path(args.out) if args.out else default_figures_dir(args.bag)
        try:
            figures = write_figures(run, out)
        except OSError as error:
            raise CliError(f"cannot write figures to {out}: {error}") from None
    timing = run.timing()
    health = run.health()
    limits = run_limit_report(run.params, run.joint_names, run.t, run.q, run.q_dot, run.effort)
    if args.json:
        print(json.dumps({"scenario": run.scenario, "joints": joints, "limits": limits, "bag": str(args.bag),
                          "closed": run.closed, "warnings": run.warnings,
                          "controller": run.controller, "samples": int(len(run.t)),
                          "timing": timing, "periods": run.periods, "miss_causes": run.miss_causes,
                          "figures": [str(p) for p in figures],
                          "degraded": health.reasons(), "parameter_changes": run.parameter_changes,
                          "diagnostics": {"levels": run.status_levels, "not_ok": run.status_problems}}))
        return degraded_status("analyze", health, args.allow_degraded)
    duration = (run.t[-1] - run.t[0] + run.control_period) if len(run.t) else 0.0
    title = (f"{run.scenario} ({run.controller}) from {args.bag}: {len(run.t)} samples, "
             f"{duration:g} s" + ("" if run.closed else " [bag not closed]"))
    print(format_summary(title, joints))
    print("\n".join(limit_lines(limits)))
    if timing:
        print(f"compute time per step: median {timing['median_us']:.1f} us, p99 {timing['p99_us']:.1f} us, "
              f"max {timing['max_us']:.1f} us, {timing['over_period']} of {timing['samples']} over the "
              f"control period")
    if run.periods is not None:
        ambiguous = run.periods["ambiguous_periods"]
        print(f"realtime periods (from the bag): {run.periods['steps']}; {periods_text(run.periods)}"
              + (f"; {ambiguous} told apart by the recorder's receive order only" if ambiguous else ""))
    if run.miss_causes is not None:
        from vsc_ros.analysis.miss_causes import miss_causes_text

        print(miss_causes_text(run.miss_causes))
    if run.parameter_changes:
        from vsc_ros.analysis.parameter_changes import change_line

        print(f"parameter changes ({len(run.parameter_changes)}, from /parameter_events):")
        for change in run.parameter_changes:
            print(f"  {change_line(change)}")
    _print_statuses(run)
    if figures:
        print(f"figures ({len(figures)}):")
        for path in figures:
            print(f"  {path}")
    return degraded_status("analyze", health, args.allow_degraded)


#: non-OK /diagnostics statuses listed in the text summary (the rest counted; --json lists all)
STATUS_LINES = 12


def _print_statuses(run) -> None:
    """The bag's /diagnostics: which nodes reported, and each non-OK status (node, run time, level, message)."""
    if not run.status_levels:
        print("diagnostics: none recorded")
        return
    nodes = ", ".join(f"{name} {sum(levels.values())}" for name, levels in sorted(run.status_levels.items()))
    problems = run.status_problems
    print(f"diagnostics ({nodes} statuses): " + (f"{len(problems)} not OK" if problems else "all OK"))
    for row in problems[:STATUS_LINES]:
        print(f"  t = {row['time_s']:8.3f} s  {row['level']:<5}  {row['node']}: {row['message']}")
    if len(problems) > STATUS_LINES:
        print(f"  ... {len(problems) - STATUS_LINES} more (--json lists them all)")


def cmd_compare(args) -> int:
    from vsc_ros.analysis.compare import compare_runs
    from vsc_ros.analysis.run_data import AnalysisError
    from vsc_ros.cli.support import CliError

    if len(args.bags) < 2:
        raise CliError("compare needs at least two bags")
    if args.labels and len(args.labels) != len(args.bags):
        raise CliError(f"{len(args.labels)} label(s) for {len(args.bags)} bag(s)")
    runs = []
    for path in args.bags:
        run = _load(path)
        _warn("compare", run)
        runs.append(run)
    labels = args.labels or [Path(p).name.rstrip("/") or str(p) for p in args.bags]
    out = Path(args.out) if args.out else Path("compare")
    try:
        table, csv_path, md_path, figures = compare_runs(runs, labels, out)
    except (AnalysisError, ValueError) as error:
        raise CliError(str(error)) from None
    except OSError as error:
        raise CliError(f"cannot write to {out}: {error}") from None
    print(table)
    print(f"table written to {md_path} and {csv_path}")
    print(f"figures ({len(figures)}):")
    for path in figures:
        print(f"  {path}")
    return 0


def cmd_animate(args) -> int:
    from vsc_ros.analysis.animation import animate_run, check_options
    from vsc_ros.cli.support import CliError, check_output_file
    from vsc_ros.core.output_files import OutputError
    from vsc_ros.scenarios.files import ScenarioError

    try:
        check_options(args.fps, args.frames)   # before the bag is read
    except ValueError as error:
        raise CliError(str(error)) from None
    if args.renderer == "mujoco":
        import os
        os.environ.setdefault("MUJOCO_GL", "egl")  # read when MuJoCo is imported: before any import of it
    run = _load(args.bag)
    _warn("animate", run)
    out = check_output_file(args.out or str(Path(args.bag.rstrip("/")).with_suffix("")) + "_arm.gif", "--out")
    try:
        written = animate_run(run, out, fps=args.fps, strip_frames=args.frames, renderer=args.renderer)
    except (ValueError, ScenarioError, OutputError) as error:
        raise CliError(str(error)) from None
    except OSError as error:
        raise CliError(f"cannot write {out}: {error}") from None
    print(f"{run.scenario}: arm motion ({len(run.t)} samples) written to {written}")
    return 0


def cmd_bag_recover(args) -> int:
    outcome = _recover(args.bag, args.keep_original)
    print(json.dumps(outcome.to_dict()) if args.json else outcome.summary())
    return 0


def cmd_bag_info(args) -> int:
    from vsc_ros.bag.reader import BagError, open_bag
    from vsc_ros.cli.support import CliError

    try:
        bag = open_bag(args.bag)
    except BagError as error:
        raise CliError(str(error)) from None
    files = [{"file": f.path.name, "finished": f.indexed, "messages": f.message_count,
              "start_ns": f.start_time_ns, "end_ns": f.end_time_ns, "failed_chunks": f.failed_chunks}
             for f in bag.files]
    if args.json:
        print(json.dumps({"bag": str(bag.path), "closed": bag.closed, "message_count": bag.message_count,
                          "start_ns": bag.start_time_ns, "end_ns": bag.end_time_ns, "files": files,
                          "topics": {name: {"type": t.type, "count": t.count} for name, t in bag.topics.items()}}))
        return 0
    span = ((bag.end_time_ns - bag.start_time_ns) / 1e9) if bag.message_count else 0.0
    print(f"{bag.path}: {'closed' if bag.closed else 'NOT closed (vsc-ros bag recover makes it whole)'}, "
          f"{bag.message_count} messages over {span:.3f} s in {len(files)} file(s)")
    for f in files:
        failed = f"; skipped {', '.join(f['failed_chunks'])}: CRC check failed" if f["failed_chunks"] else ""
        print(f"  {f['file']}: {f['messages']} messages{'' if f['finished'] else f' (no summary/footer{failed})'}")
    width = max((len(name) for name in bag.topics), default=0)
    for name, t in bag.topics.items():
        print(f"  {name:<{width}}  {t.count:>9}  {t.type}")
    return 0


def add_commands(subparsers) -> None:
    """Register ``analyze``, ``compare``, ``animate`` and ``bag`` on the ``vsc-ros`` subparsers."""
    analyze = subparsers.add_parser("analyze", help="metrics and figures from a recorded bag")
    analyze.add_argument("bag", help="bag directory (metadata.yaml + .mcap) or one .mcap file")
    analyze.add_argument("--out",
                         help="figure directory (default: BAG/figures; for a .mcap file FILE_figures next to it)")
    analyze.add_argument("--json", action="store_true",
                         help="print metrics as JSON (the simulate --json schema plus bag, closed, warnings)")
    analyze.add_argument("--no-figures", action="store_true", help="metrics only")
    analyze.add_argument("--allow-degraded", action="store_true",
                         help=f"exit 0 for a run that was not controlled throughout (else {DEGRADED_EXIT})")
    analyze.add_argument("--recover", action="store_true",
                         help="a bag that was not closed is first rewritten as a closed one (vsc-ros bag recover)")
    analyze.set_defaults(func=cmd_analyze)

    compare = subparsers.add_parser("compare", help="overlay figures and a metrics table of several bags")
    compare.add_argument("bags", nargs="+", metavar="BAG", help="two or more bags")
    compare.add_argument("--out", help="output directory (default: ./compare)")
    compare.add_argument("--labels", nargs="+", help="one label per bag (default: the bag names)")
    compare.set_defaults(func=cmd_compare)

    animate = subparsers.add_parser("animate", help="the arm's motion from a bag (forward kinematics of the recorded "
                                                    "angles, the reference as a ghost), headless")
    animate.add_argument("bag", help="bag directory (metadata.yaml + .mcap) or one .mcap file")
    animate.add_argument("--out", help="FILE.gif | FILE.mp4 (needs ffmpeg) | FILE.png (a strip of --frames frames); "
                                       "default: BAG_arm.gif")
    animate.add_argument("--fps", type=float, default=25.0, help="gif/mp4: frames per second of run time")
    animate.add_argument("--frames", type=int, default=6, help="png: frames in the strip")
    animate.add_argument("--renderer", choices=("matplotlib", "mujoco"), default="matplotlib",
                         help="mujoco: MuJoCo's offscreen renderer (EGL by default, MUJOCO_GL=osmesa for OSMesa; "
                              ".gif or .png)")
    animate.set_defaults(func=cmd_animate)

    bag = subparsers.add_parser("bag", help="inspect a bag, or recover one whose recorder was killed")
    bag_sub = bag.add_subparsers(dest="bag_command", required=True)
    recover = bag_sub.add_parser("recover", help="rewrite a bag that was not closed into a closed one, in place "
                                                 "(every message that reached the disk; original kept until done)")
    recover.add_argument("bag", help="bag directory (metadata.yaml + .mcap files) or one .mcap file")
    recover.add_argument("--keep-original", action="store_true",
                         help="keep each rewritten file's original beside it as FILE.unrecovered")
    recover.add_argument("--json", action="store_true")
    recover.set_defaults(func=cmd_bag_recover)
    info = bag_sub.add_parser("info", help="files, topics and counts of a bag (split bags as one)")
    info.add_argument("bag")
    info.add_argument("--json", action="store_true")
    info.set_defaults(func=cmd_bag_info)
