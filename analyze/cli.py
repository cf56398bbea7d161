"""``analyze``: read driftlab recordings and report on their constraint drift.

    analyze summary recordings/            the per-run table
    analyze summary recordings/ --json     the same, for scripts (the entries of summary.json)
    analyze report recordings/ --out DIR   DIR/report.html, report.md (+ figures/) and summary.json
    analyze replay runs/*.mcap --rrd OUT.rrd [--spawn | --serve-web]
                                           the runs as one Rerun recording, overlaid

Exit codes: 0 done, 2 bad input (a missing or unreadable recording) or an output that could
not be written (a full disk), 130 interrupted (Ctrl-C; nothing half-written is left).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from analyze.recordings import RecordingError, load_each
from analyze.report import OutputError, write_report
from analyze.summary import run_summaries, terminal_table

EXIT_USAGE, EXIT_INTERRUPTED = 2, 130


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="analyze", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    summary = commands.add_parser("summary", help="per run: status, cost, residuals (max, final, RMS, growth law)")
    summary.add_argument("paths", nargs="+", help="recordings, or folders of them")
    summary.add_argument("--json", action="store_true", help="print JSON records instead of a table")
    report = commands.add_parser("report", help="the drift report: HTML, Markdown and summary.json")
    report.add_argument("paths", nargs="+", help="recordings, or folders of them")
    report.add_argument("--out", required=True, help="output folder (created if needed)")
    replay = commands.add_parser("replay", help="the runs as one Rerun recording (.rrd), overlaid in one scene")
    replay.add_argument("paths", nargs="+", help="recordings, or folders of them")
    replay.add_argument("--rrd", type=Path, required=True, metavar="OUT.rrd", help="the Rerun file to write")
    viewer = replay.add_mutually_exclusive_group()
    viewer.add_argument("--spawn", action="store_true", help="then open it in the native Rerun viewer")
    viewer.add_argument("--serve-web", action="store_true", help="then serve it to a web viewer (until Ctrl-C)")
    return parser


def _summary(args) -> int:
    entries = run_summaries(load_each(args.paths), progress=None)
    print(json.dumps(entries, indent=2, allow_nan=False) if args.json else terminal_table(entries))
    return 0


def _report(args) -> int:
    paths = write_report(load_each(args.paths), args.out, progress=None)
    print(f"report: {paths['html']}, {paths['markdown']}, {paths['json']}")
    return 0


def _replay(args) -> int:
    from analyze.replay import ReplayError, write_rrd  # imports rerun: only for this command

    recordings = load_each(args.paths)
    if not len(recordings):
        raise RecordingError(f"no recordings in {' '.join(args.paths)}")
    try:
        samples = write_rrd(recordings, args.rrd)
    except ReplayError as error:
        print(f"analyze: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except RuntimeError as error:  # Rerun's file writer stopped (a full disk: it logged why just before)
        print(f"analyze: error: cannot write {args.rrd}: {' '.join(str(error).split())}", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {args.rrd}: {len(recordings)} run(s), {samples} samples (open it with: rerun {args.rrd})")
    viewer = [sys.executable, "-m", "rerun", *(["--serve-web"] if args.serve_web else []), str(args.rrd)]
    if args.spawn:
        subprocess.Popen(viewer, start_new_session=True)
    elif args.serve_web:
        try:
            subprocess.run(viewer, check=False)
        except KeyboardInterrupt:
            pass
    return 0


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.command == "replay":
            return _replay(args)
        return {"summary": _summary, "report": _report}[args.command](args)
    except (RecordingError, OutputError) as error:
        print(f"analyze: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # `analyze summary ... | head`: the reader has seen enough
        sys.stdout = None
        return 0
    except KeyboardInterrupt:  # the report and the replay write under temporary names: nothing is half-written
        print("analyze: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
