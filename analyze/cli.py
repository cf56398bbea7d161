"""``analyze``: read driftlab recordings and report on their constraint drift.

    analyze summary recordings/            the per-run table
    analyze summary recordings/ --json     the same, for scripts

Exit codes: 0 done, 2 bad input (a missing or unreadable recording).
"""

from __future__ import annotations

import argparse
import sys

from analyze.recordings import RecordingError, load_all
from analyze.summary import summarize

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="analyze", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    summary = commands.add_parser("summary", help="one line per run: status, cost, maximal residuals")
    summary.add_argument("paths", nargs="+", help="recordings, or folders of them")
    summary.add_argument("--json", action="store_true", help="print JSON records instead of a table")
    return parser


def _summary(args) -> int:
    table = summarize(load_all(args.paths))
    if args.json:
        print(table.to_json(orient="records", indent=2))
    else:
        for model, rows in table.groupby("model", sort=False):
            rows = rows.drop(columns=["file", "model"]).dropna(axis="columns", how="all")
            print(f"{model}:\n{rows.to_string(index=False, float_format=lambda v: f'{v:.3g}')}\n")
    return 0


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return _summary(args)
    except RecordingError as error:
        print(f"analyze: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # `analyze summary ... | head`: the reader has seen enough
        sys.stdout = None
        return 0


if __name__ == "__main__":
    sys.exit(main())
