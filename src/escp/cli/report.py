"""`escp report`: tables and figures of run folders."""

from __future__ import annotations

from pathlib import Path

from escp.cli.parsing import OneLineErrors
from escp.errors import ConfigError


def report_command(argv: list[str]) -> None:
    """`escp report DIR... --out OUT`."""
    from escp.report import build

    parser = OneLineErrors(
        prog="escp report",
        description="Tables and figures of run folders (or folders of runs, such as a "
        "sweep's) in OUT/report.md and a self-contained OUT/report.html.",
    )
    parser.add_argument("dirs", nargs="+", type=Path, help="run folders or folders of runs")
    parser.add_argument("--out", type=Path, required=True, help="the folder to write")
    parser.add_argument(
        "--format",
        nargs="+",
        default=["png"],
        metavar="FMT",
        help="figure formats besides PNG: pdf, svg (vector, for papers)",
    )
    parser.add_argument("--dpi", type=int, default=150, help="resolution of PNG figures")
    parser.add_argument(
        "--label",
        action="append",
        default=[],
        metavar="METHOD=SHORT",
        help="name a method (its full name as the report shows it) by a short label; the "
        "labelled methods lead each table, in the order of these flags (METHOD=METHOD "
        "only orders)",
    )
    args = parser.parse_args(argv)
    if args.out.exists() and not args.out.is_dir():
        raise ConfigError(f"--out {args.out} exists and is not a folder")
    labels = {}
    for item in args.label:
        name, sep, short = item.rpartition("=")
        if not sep or not name.strip() or not short.strip():
            raise ConfigError(f"--label takes METHOD=SHORT, got {item!r}")
        if name.strip() in labels:
            raise ConfigError(f"--label names {name.strip()!r} twice; give each method once")
        labels[name.strip()] = short.strip()
    written = build(args.dirs, args.out, tuple(args.format), args.dpi, labels)
    print(f"written: {', '.join(str(p) for p in written[:2])} and {len(written) - 2} figures")
