"""``vsc-ros design``: switching gains from the papers' own conditions over an uncertainty box, verified."""
from __future__ import annotations

import json
import math


def _verify(args, report, base_name, table_file=None) -> list[dict]:
    """K-sample Monte Carlo (the montecarlo engine) over the same box, the same seed for every gain set: the
    current and the proposed gains; with robust tables (``table_file``) the proposed gains with the nominal
    tables and with the robust ones."""
    from vsc_ros.cli.studies import Progress, engine_from
    from vsc_ros.studies import design, montecarlo

    sets = [("current gains", design.gain_assignments(report, "current"))]
    proposed = design.gain_assignments(report, "proposed")
    if proposed and table_file is None:
        sets.append(("proposed gains", proposed))
    elif proposed:
        sets += [("proposed gains, nominal tables", proposed),
                 ("proposed gains, robust tables", [f"table.file={table_file}"] + proposed)]
    studies = []
    with engine_from(args) as engine:
        for label, assignments in sets:
            if not assignments:
                continue
            study = montecarlo.run_study(base_name, args.verify, args.seed, report["vary"],
                                         list(args.set) + assignments, None, engine, args.tolerance,
                                         progress=Progress(f"verify {label}"))
            study["controller"] = f"{study['controller']} ({label})"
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
    from vsc_ros.cli.support import CliError

    if not (math.isfinite(args.tolerance) and args.tolerance > 0):   # as montecarlo's: NaN is no JSON either
        raise CliError(f"--tolerance must be a finite number > 0 (rad), got {args.tolerance}")
    if args.verify is not None and args.verify < 1:
        raise CliError(f"--verify must be >= 1 samples, got {args.verify}")
    base = scenarios.apply_overrides(scenarios.load(args.scenario), list(args.set))
    if (args.reach is not None or args.robust_tables) and base["controller"] != "tvsc":
        raise CliError(f"--reach / --robust-tables: paper 000's (11) with TVSC's look-up tables; the scenario's "
                       f"controller is {base['controller']}")
    if args.reach is not None:
        if args.robust_tables or args.verify or args.out:
            raise CliError("--reach reports the reach of (11) only: leave out --robust-tables, --verify and --out")
        from vsc_ros.cli.design_tables import reach_report
        return reach_report(args, base)
    if args.robust_tables:
        if args.out and not args.tables_out:
            raise CliError("--out with --robust-tables needs --tables-out FILE.npz: the designed scenario loads it")
        from vsc_ros.cli.design_tables import robust_table_file
        with robust_table_file(args, base) as (path, summary):
            return _design(args, scenarios.apply_overrides(base, [f"table.file={path}"]),
                           dict(summary, file=str(path) if args.tables_out else None), path)
    if args.robust_tau:
        raise CliError("--robust-tau is part of --robust-tables: give --robust-tables too")
    if args.tables_out:
        raise CliError("--tables-out is where --robust-tables writes its tables: give --robust-tables too")
    return _design(args, base)


def _design(args, base, robust=None, table_file=None) -> int:
    from vsc_ros import scenarios
    from vsc_ros.cli.support import CliError, atomic_output, check_output_file
    from vsc_ros.studies import design, design_lp
    from vsc_ros.studies.engine import EngineError

    out = check_output_file(args.out, "--out") if args.out else None
    report = design.design(base, args.vary, args.margin, args.samples, args.seed, args.tube_rad, args.tube_velocity,
                           scale_layer=args.scale_layer, tube_samples=args.tube_samples, phi_from=args.phi_from,
                           keep_layer=args.keep_layer, layer_target=args.layer_target)
    report["robust_tables"] = robust
    if out is not None and not design.gain_assignments(report, "proposed"):
        print(design.format_report(report))
        raise CliError(f"--out {args.out}: no gain satisfies the conditions over this box, nothing written")
    verification = []
    if args.verify:
        try:
            verification = _verify(args, report, args.scenario, table_file)
        except EngineError as error:
            raise CliError(str(error)) from None
    if out is not None:
        with atomic_output(out, "w", "--out") as handle:
            handle.write(design.designed_scenario(scenarios.scenario_path(args.scenario), report))
    if args.json:
        from vsc_ros.studies.montecarlo_outputs import without_trajectories
        print(json.dumps(dict(report, verification=[without_trajectories(s) for s in verification])))
        return 0
    if robust is not None:
        print(design_lp.format_robust(robust))
        print(f"the design below uses them (table.file = {robust['file'] or 'a temporary file'}):")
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
    from vsc_ros.studies import design, design_lp, montecarlo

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
                        help="widen the boundary layer (Phi, IVSC delta_1) to the smallest one that keeps the "
                             "sampled loop's lambda Ts <= 1 with the proposed gains whenever it is above 1 (by "
                             "default only when the loop cannot hold the gain, lambda Ts >= 2)")
    parser.add_argument("--reach", nargs="*", metavar="COLUMN",
                        help="only report the reach of paper 000 (11): the widest box of the --vary shape (the upper "
                             "ends of COLUMNs, default all, scaled by bisection) on which it can hold with any table "
                             "(an LP per cell) and with the scenario's tables, and the blocking plants past it")
    parser.add_argument("--robust-tables", action="store_true",
                        help="TVSC: design with mu^ per cell from the LP over the box (vsc-ros table --robust); "
                             "--verify then runs the proposed gains with the nominal and with the robust tables")
    from vsc_ros.cli.design_tables import add_tau_option
    add_tau_option(parser)
    parser.add_argument("--tables-out", metavar="FILE.npz", help="keep the --robust-tables tables in this file")
    parser.add_argument("--lp-points", type=int, default=design_lp.DEFAULT_POINTS,
                        help="plants per varied column in the LPs of --reach / --robust-tables (default %(default)s)")
    parser.add_argument("--layer-target", type=float, default=1.0,
                        help="TVSC: the lambda Ts the widened layer is sized for, in (0, 2) (default %(default)s: "
                             "sigma keeps its sign; nearer 2 a thinner layer, less error inside it, less margin)")
    parser.add_argument("--keep-layer", action="store_true",
                        help="keep the scenario's boundary layer even when the sampled loop cannot hold the proposed "
                             "gain with it (lambda Ts >= 2; by default the proposal widens it to lambda Ts = 1)")
    parser.add_argument("--phi-from", default="8", choices=design.PHI_FROM,
                        help="IVSC: the proposed phi from (8) with the law or from (23c) as printed "
                             "(default %(default)s)")
    parser.add_argument("--verify", type=int, metavar="K", help="K-sample Monte Carlo, current vs proposed gains")
    parser.add_argument("--tolerance", type=float, default=montecarlo.DEFAULT_TOLERANCE_RAD,
                        help="--verify success: metric <= this (rad)")
    add_engine_options(parser)
    parser.add_argument("--out", metavar="FILE.yaml", help="write the scenario with the proposed gains")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.set_defaults(func=cmd_design)
