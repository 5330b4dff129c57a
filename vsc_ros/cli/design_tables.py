"""``vsc-ros table --robust`` and ``vsc-ros design --reach / --robust-tables``: paper 000's (11) with the table
chosen for the box (:mod:`vsc_ros.studies.design_lp`)."""
from __future__ import annotations

import json
import tempfile
from contextlib import contextmanager
from pathlib import Path


def cmd_robust_table(args, params) -> int:
    """``vsc-ros table --robust --vary ...``: the LP tables over the box, the summary, the file (``--out``)."""
    from vsc_ros.cli.support import CliError, atomic_output, check_output_file, write_or_print
    from vsc_ros.studies import design_lp
    from vsc_ros.studies.montecarlo import StudyError

    if not args.vary:
        raise CliError("--robust needs the box: --vary NAME=uniform(a,b) (as montecarlo's)")
    out = check_output_file(args.out, "--out") if args.out else None
    try:
        tables, summary = design_lp.robust_tables(params, args.vary, args.lp_points, args.robust_tau)
    except StudyError as error:
        raise CliError(str(error)) from None
    if out is not None and out.suffix == ".npz":
        with atomic_output(out, "wb") as handle:
            tables.save(handle)
        print(design_lp.format_robust(summary))
        print(f"tables saved to {args.out} (table.file loads them; tau* "
              f"{'from the LP too' if args.robust_tau else 'is the nominal table' + chr(39) + 's'})")
        return 0
    if args.format == "json":
        text = json.dumps(dict(tables.to_json_dict(), robust=summary))
    else:
        text = {"text": tables.to_text, "csv": tables.to_csv}[args.format]()
        if args.format == "text":
            text = design_lp.format_robust(summary) + "\n\n" + text
    write_or_print(text, out, args.out)
    return 0


def reach_report(args, base) -> int:
    """``vsc-ros design --reach``: print the reach of (11) (text or ``--json``)."""
    from vsc_ros.studies import design_lp

    terms = list(args.vary) or list(base.get("montecarlo.vary") or [])
    result = design_lp.reach(base, terms, args.reach, args.lp_points, args.tube_rad, args.tube_velocity)
    print(json.dumps(result) if args.json else design_lp.format_reach(result))
    return 0


@contextmanager
def robust_table_file(args, base):
    """The robust tables of the box in a file (``--tables-out``, else a temporary one removed at the end):
    yields (their path, the summary)."""
    from vsc_ros.cli.support import atomic_output, check_output_file
    from vsc_ros.studies import design_lp

    terms = list(args.vary) or list(base.get("montecarlo.vary") or [])
    keep = check_output_file(args.tables_out, "--tables-out") if args.tables_out else None
    tables, summary = design_lp.robust_tables(base, terms, args.lp_points, args.robust_tau)
    if keep is not None:
        with atomic_output(keep, "wb") as handle:
            tables.save(handle)
        yield keep.resolve(), summary
        return
    with tempfile.TemporaryDirectory(prefix="vsc_ros_robust_tables_") as directory:
        path = Path(directory) / "robust_tables.npz"
        tables.save(path)
        yield path, summary


def add_table_options(parser) -> None:
    """``--robust``, ``--vary``, ``--lp-points`` on ``vsc-ros table``."""
    from vsc_ros.studies import design_lp

    parser.add_argument("--robust", action="store_true",
                        help="mu^ per cell from an LP minimising the worst row sum of paper 000 (11) over the "
                             "--vary box (scipy HiGHS; tau* nominal unless --robust-tau)")
    parser.add_argument("--vary", action="append", default=[], metavar="NAME=DIST",
                        help="with --robust: the box, as montecarlo's --vary")
    parser.add_argument("--lp-points", type=int, default=design_lp.DEFAULT_POINTS,
                        help="with --robust: plants per varied column in the LP (default %(default)s)")
    add_tau_option(parser)


def add_tau_option(parser) -> None:
    """``--robust-tau``: tau^ per cell from an LP over the box too."""
    parser.add_argument("--robust-tau", action="store_true",
                        help="with robust tables: tau^ per cell from an LP minimising (13)'s table term over the "
                             "box too (else tau* stays nominal)")
