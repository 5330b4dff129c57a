"""``vsc-ros design``: switching gains from the papers' own conditions over an uncertainty box, verified."""
from __future__ import annotations

import json


def _verify(args, report, base_name) -> list[dict]:
    """K-sample Monte Carlo (the montecarlo engine) over the same box, current and proposed gains."""
    from vsc_ros.cli.studies import Progress, engine_from
    from vsc_ros.studies import design, montecarlo

    studies = []
    with engine_from(args) as engine:
        for which in ("current", "proposed"):
            assignments = design.gain_assignments(report, which)
            if not assignments:
                continue
            study = montecarlo.run_study(base_name, args.verify, args.seed, report["vary"],
                                         list(args.set) + assignments, None, engine, args.tolerance,
                                         progress=Progress(f"verify {which}"))
            study["controller"] = f"{study['controller']} ({which} gains)"
            studies.append(study)
    return studies


def format_verification(studies: list[dict]) -> str:
    """Success share, p95 and max of the metric, and the p95 effort, per gain set and joint."""
    from vsc_ros.studies.montecarlo_outputs import format_comparison

    lines = [format_comparison(studies), "", "| gains | joint | peak abs tau p95 | tau TV p95 |",
             "| --- | --- | ---: | ---: |"]
    for study in studies:
        for joint in study["summary"]["joints"]:
            q = joint["quantiles"]
            lines.append(f"| {study['controller']} | {joint['name']} | {q['peak_abs_effort']['p95']:.4g} | "
                         f"{q['effort_total_variation']['p95']:.4g} |")
        lines.append(f"| {study['controller']} | all joints | success {study['summary']['success_fraction']:.1%} | |")
    return "\n".join(lines)


def cmd_design(args) -> int:
    from vsc_ros import scenarios
    from vsc_ros.cli.support import CliError, atomic_output, check_output_file
    from vsc_ros.studies import design
    from vsc_ros.studies.engine import EngineError

    if args.verify is not None and args.verify < 1:
        raise CliError(f"--verify must be >= 1 samples, got {args.verify}")
    out = check_output_file(args.out, "--out") if args.out else None
    base = scenarios.apply_overrides(scenarios.load(args.scenario), list(args.set))
    report = design.design(base, args.vary, args.margin, args.samples, args.seed, args.tube_rad, args.tube_velocity,
                           scale_layer=args.scale_layer, tube_samples=args.tube_samples)
    if out is not None and not design.gain_assignments(report, "proposed"):
        print(design.format_report(report))
        raise CliError(f"--out {args.out}: no gain satisfies the conditions over this box, nothing written")
    verification = []
    if args.verify:
        try:
            verification = _verify(args, report, args.scenario)
        except EngineError as error:
            raise CliError(str(error)) from None
    if out is not None:
        with atomic_output(out, "w", "--out") as handle:
            handle.write(design.designed_scenario(scenarios.scenario_path(args.scenario), report))
    if args.json:
        from vsc_ros.studies.montecarlo_outputs import without_trajectories
        print(json.dumps(dict(report, verification=[without_trajectories(s) for s in verification])))
        return 0
    print(design.format_report(report))
    if verification:
        print()
        print(format_verification(verification))
    if out is not None:
        print(f"written: {out}")
    return 0


def add_commands(subparsers) -> None:
    """Register ``design`` on the ``vsc-ros`` subparsers."""
    from vsc_ros.cli.studies import add_engine_options
    from vsc_ros.studies import design, montecarlo

    parser = subparsers.add_parser("design", help="switching gains from paper 000 (13) / paper 003 (23) over a box")
    parser.add_argument("scenario", help="scenario name or YAML file (tvsc, model_smc or ivsc)")
    parser.add_argument("--vary", action="append", default=[], metavar="NAME=DIST",
                        help="the box, as montecarlo's --vary (default: the scenario's montecarlo.vary)")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="fixed override")
    parser.add_argument("--margin", type=float, default=design.DEFAULT_MARGIN, help="proposed = bound x margin")
    parser.add_argument("--samples", type=int, default=design.DEFAULT_SAMPLES,
                        help="random box points besides the corners (default %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the box draws, the tube and --verify")
    parser.add_argument("--tube-rad", type=float, default=design.DEFAULT_TUBE_RAD,
                        help="position half-width of the tube around the reference (rad, default %(default)s)")
    parser.add_argument("--tube-velocity", type=float, default=design.DEFAULT_TUBE_VELOCITY,
                        help="velocity half-width of the tube (rad/s, default %(default)s)")
    parser.add_argument("--tube-samples", type=int, default=design.TUBE_SAMPLES,
                        help="random tube points per reference instant besides its centre (default %(default)s)")
    parser.add_argument("--scale-layer", action="store_true",
                        help="also widen the boundary layer (Phi, IVSC delta_1) to the smallest one that keeps the "
                             "sampled loop's lambda Ts <= 1 with the proposed gains; a rule for the sampled loop, "
                             "not a paper's")
    parser.add_argument("--verify", type=int, metavar="K", help="K-sample Monte Carlo, current vs proposed gains")
    parser.add_argument("--tolerance", type=float, default=montecarlo.DEFAULT_TOLERANCE_RAD,
                        help="--verify success: metric <= this (rad)")
    add_engine_options(parser)
    parser.add_argument("--out", metavar="FILE.yaml", help="write the scenario with the proposed gains")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.set_defaults(func=cmd_design)
