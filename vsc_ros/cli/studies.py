"""``vsc-ros montecarlo`` and the engine options it shares with ``vsc-ros sweep`` (--workers, --scheduler)."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path


def add_engine_options(parser) -> None:
    """--workers or --scheduler: where a study's simulations run (see :func:`engine_from`)."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--workers", type=int, help="Dask LocalCluster worker processes (default: this machine's cores)")
    group.add_argument("--scheduler", metavar="ADDRESS", help="run on an existing Dask cluster, e.g. tcp://HOST:8786")


def engine_from(args, tasks: int | None = None):
    """The :class:`vsc_ros.studies.engine.Engine` the --workers / --scheduler options ask for; with
    ``tasks`` (the study's simulations) --workers is first checked against them and the machine."""
    from vsc_ros.studies.engine import Engine, check_workers

    if tasks is not None:
        check_workers(args.workers, tasks)
    return Engine(workers=args.workers, scheduler=args.scheduler)


class Progress:
    """``samples done / total, rate, time left`` on stderr while a study runs (one line, redrawn)."""

    def __init__(self, label: str, every_s: float = 0.5):
        self.label = label
        self.every_s = every_s
        self.last = 0.0
        self.tty = sys.stderr.isatty()

    def __call__(self, done: int, total: int, elapsed: float) -> None:
        now = time.monotonic()
        if done < total and now - self.last < self.every_s:
            return
        self.last = now
        rate = done / elapsed if elapsed > 0 else 0.0
        left = (total - done) / rate if rate > 0 else float("nan")
        line = f"{self.label}: {done}/{total} samples, {rate:.1f} samples/s, {left:.0f} s left"
        print(("\r" + line) if self.tty else line, end="" if self.tty and done < total else "\n",
              file=sys.stderr, flush=True)


def _study_input(args) -> tuple[list[str], str | None, Path]:
    """The scenario names, metric and output directory of ``vsc-ros montecarlo``: every option (names,
    sizes, distributions, draws, metric, tolerance, seed, workers, --out) checked before any work."""
    import math

    from vsc_ros import scenarios
    from vsc_ros.cli.support import CliError, check_output_dir
    from vsc_ros.studies import montecarlo
    from vsc_ros.studies.engine import EngineError, check_workers

    names = [args.scenario]
    if args.controllers is not None:
        loaded = scenarios.load(args.scenario)
        arm = loaded["arm"]   # the papers' arms; a URDF arm's scenarios are named by their suffix (ivsc_ur5)
        own, law = str(loaded.get("scenario", "")), str(loaded["controller"])
        if arm == "urdf" and own.startswith(f"{law}_"):
            arm = own[len(law) + 1:]
        names = [f"{controller.strip()}_{arm}" for controller in args.controllers.split(",") if controller.strip()]
        if not names:
            raise CliError(f"--controllers {args.controllers!r}: names no controller (e.g. tvsc,ivsc)")
        for name in names:
            scenarios.scenario_path(name)  # unknown controller -> the list of scenarios
    if args.seed < 0:
        raise CliError(f"--seed must be >= 0 (numpy's Generator takes no negative seed), got {args.seed}")
    if not (math.isfinite(args.tolerance) and args.tolerance > 0):
        raise CliError(f"--tolerance must be a finite number > 0 (rad), got {args.tolerance}")
    metric = args.metric or ("final_abs_error_rad" if len(names) > 1 else None)
    if args.samples < 1:
        raise montecarlo.StudyError(f"--samples must be >= 1, got {args.samples}")
    total = args.samples * len(names) * (args.duration or max(scenarios.load(n)["duration"] for n in names))
    if total > args.max_simulated_s:
        raise montecarlo.StudyError(f"{args.samples} samples x {len(names)} scenario(s) = {total:g} simulated s is "
                                    f"more than --max-simulated-s {args.max_simulated_s:g}; refused before starting")
    montecarlo.check_study_size(args.samples, len(names))   # short samples pass the guard above: memory
    try:
        check_workers(args.workers, args.samples)
    except EngineError as error:
        raise CliError(str(error)) from None
    for name in names:  # every input checked (names, distributions, draws) before the cluster starts
        base = montecarlo.study_rows_base(name, args.set, args.duration)
        if metric:
            montecarlo.check_metric(metric, base)
        terms = args.vary or scenarios.load(args.scenario).get("montecarlo.vary") or []
        variations = [montecarlo.parse_variation(t) for t in terms]
        montecarlo.check_variations_act(base, variations)
        montecarlo.sample_rows(base, montecarlo.draw_samples(base, variations, args.samples, args.seed), args.samples)
    label = Path(args.scenario).stem   # a scenario file's path names a directory under runs/ by its stem
    out = Path(args.out or f"runs/montecarlo-{label}-{time.strftime('%Y%m%d-%H%M%S')}")
    return names, metric, check_output_dir(out, "--out")


def cmd_montecarlo(args) -> int:
    from vsc_ros.cli.support import CliError
    from vsc_ros.studies import montecarlo, montecarlo_outputs
    from vsc_ros.studies.engine import EngineError

    names, metric, out = _study_input(args)
    studies = []
    try:
        with engine_from(args) as engine:
            for name in names:
                studies.append(montecarlo.run_study(
                    name, args.samples, args.seed, args.vary, args.set, args.duration, engine, args.tolerance, metric,
                    args.max_simulated_s, trajectories=not args.no_figures, progress=Progress(name),
                    base_for_vary=args.scenario))
    except EngineError as error:
        raise CliError(str(error)) from None
    written = montecarlo_outputs.write_outputs(studies, out, args.format, figures=not args.no_figures)
    if args.json:
        documents = [montecarlo_outputs.without_trajectories(s) for s in studies]
        print(json.dumps(documents[0] if len(documents) == 1 else {"studies": documents}))
        return 0
    for study in studies:
        print(montecarlo_outputs.format_study(study))
        print()
    if len(studies) > 1:
        print(montecarlo_outputs.format_comparison(studies))
        print()
    print(f"written to {out}/: " + ", ".join(str(p.relative_to(out)) for p in written))
    return 0


def add_commands(subparsers) -> None:
    """Register ``montecarlo`` on the ``vsc-ros`` subparsers."""
    from vsc_ros.studies import montecarlo
    parser = subparsers.add_parser("montecarlo",
                                   help="Monte Carlo over the plant's uncertainty (paper 003 Fig. 3), on Dask")
    parser.add_argument("scenario", help="scenario name or YAML file; with --controllers, the arm's scenarios")
    parser.add_argument("--samples", type=int, required=True, help="number of sampled plants")
    parser.add_argument("--seed", type=int, default=0, help="seed of the one Generator every sample is drawn from")
    parser.add_argument("--vary", action="append", default=[], metavar="NAME=DIST",
                        help="uniform(a,b) | normal(m,s) | choice(v,...); NAME[i] is link i (from 1); "
                             "default: the scenario's montecarlo.vary")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="fixed override")
    parser.add_argument("--duration", type=float, help="seconds per sample (default: the scenario's)")
    parser.add_argument("--controllers", help="compare these on the same samples, e.g. tvsc,ivsc,model_smc,"
                                              "computed_torque (scenarios CONTROLLER_ARM)")
    parser.add_argument("--tolerance", type=float, default=montecarlo.DEFAULT_TOLERANCE_RAD,
                        help="success: metric <= this (rad), default %(default)s")
    parser.add_argument("--metric", help="metric the tolerance applies to (default: max_ideal_deviation_rad where "
                                         "the scenario defines an ideal response, else final_abs_error_rad)")
    add_engine_options(parser)
    parser.add_argument("--out", help="output directory (default runs/montecarlo-<scenario>-<time>/)")
    parser.add_argument("--format", default="parquet", choices=("parquet", "csv"), help="rows file format")
    parser.add_argument("--no-figures", action="store_true")
    parser.add_argument("--max-simulated-s", type=float, default=montecarlo.DEFAULT_MAX_SIMULATED_S,
                        help="refuse larger studies before starting (default %(default)g)")
    parser.add_argument("--json", action="store_true", help="print the study as JSON")
    parser.set_defaults(func=cmd_montecarlo)
