"""``bsl study turbidity``: the parser and the printing; the study is
:func:`bsl_studies.turbidity.run_turbidity_study`.
"""
from __future__ import annotations

# (heavy imports inside the functions: the CLI imports this module to build its parser)


def cmd_study(args) -> int:
    """``bsl study turbidity``: run the study, print the headline table."""
    from bsl_studies.turbidity import run_turbidity_study

    r = run_turbidity_study(args.out, quick=args.quick, workers=args.workers, seed=args.seed,
                            progress=not args.quiet)
    print(r.table)
    print(f"written: {r.report.parent.resolve()}")
    return 0


def add_parser(subparsers):
    """Register ``bsl study turbidity --out DIR [--quick] [--workers N]`` on an argparse subparsers object."""
    p = subparsers.add_parser("study", help="accuracy studies on rendered scenes")
    sub = p.add_subparsers(dest="study", required=True)
    t = sub.add_parser("turbidity", help="water ladder x range on a plane: stripe contrast and SNR, centreline error "
                                         "vs truth, plane RMS / bias, single-scattering model; table, plots, report")
    t.add_argument("--out", required=True, help="output folder (its study files are replaced when the run completes)")
    t.add_argument("--quick", action="store_true", help="small smoke version (2 waters x 2 ranges, 320x256, 4 spp)")
    t.add_argument("--workers", type=int, default=0, help="local worker processes for the cells (0: this process)")
    t.add_argument("--seed", type=int, default=0, help="render and sensor noise seed")
    t.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=cmd_study)
    return p
