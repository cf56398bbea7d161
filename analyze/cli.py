"""``analyze``: read driftlab recordings and report on their constraint drift.

    analyze summary recordings/            the per-run table
    analyze summary recordings/ --json     the same, for scripts (the entries of summary.json)
    analyze report recordings/ --out DIR   DIR/report.html, report.md (+ figures/) and summary.json
    analyze replay runs/*.mcap --rrd OUT.rrd [--spawn | --serve-web]
                                           the runs as one Rerun recording, overlaid
    analyze check recordings/ --bounds bounds.toml [--json] [--junit-xml OUT.xml]
                                           every run against the bounds that apply to it

Exit codes: 0 done, 2 bad input (a missing path, no readable recording, a bad bounds file)
or an output that could not be written (a full disk), 4 done with the readable recordings,
but some files were not (each named on stderr; summary, report and replay), 130 interrupted
(Ctrl-C; nothing half-written is left); `analyze check`: 0 when every bound holds, 1 when
any is exceeded.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from urllib.parse import quote

from analyze.bounds import BoundsError, check, checks_table, junit_target, load_bounds, write_junit_xml
from analyze.recordings import NoReadableRecording, RecordingError, load_each
from analyze.output import CommandParser, OutputError, one_line, printable
from analyze.summary import run_summaries, terminal_table

EXIT_EXCEEDED = 1
EXIT_USAGE, EXIT_INTERRUPTED = 2, 130
WEB_PORT, GRPC_PORT = 9090, 9876  # --serve-web: Rerun's default ports, the web viewer's and its data's
EXIT_SOME_UNREADABLE = 4  # done with the readable recordings; some inputs were not (each named on stderr)


def build_parser() -> argparse.ArgumentParser:
    parser = CommandParser(prog="analyze", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True, parser_class=CommandParser)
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
    viewer.add_argument("--spawn", action="store_true", help="then open it in the native Rerun viewer (needs a display)")
    viewer.add_argument("--serve-web", action="store_true", help="then serve it to a web viewer until Ctrl-C, on "
                        f"ports {WEB_PORT} (the viewer) and {GRPC_PORT} (the data); prints the address to open")
    bounds = commands.add_parser("check", help="every run against the bounds that apply to it (docs/bounds.md)")
    bounds.add_argument("paths", nargs="+", help="recordings, or folders of them")
    bounds.add_argument("--bounds", type=Path, required=True, metavar="FILE", help="the bounds file (TOML)")
    bounds.add_argument("--json", action="store_true", help="print the checks as JSON instead of a table")
    bounds.add_argument("--junit-xml", metavar="OUT",
                        help="also write the checks as JUnit XML (a new file or one it wrote before; - for stdout)")
    return parser


def _check(args) -> int:
    bounds = load_bounds(args.bounds)  # a bad file is reported before any recording is read
    # an existing file it would replace is refused before any work
    if args.junit_xml is not None and junit_target(args.junit_xml) == "stdout" and args.json:
        raise OutputError("--json and --junit-xml - would both write to stdout")
    recordings = load_each(args.paths)
    if not len(recordings):
        raise RecordingError(f"no recordings in {' '.join(args.paths)}")
    checks = check(recordings, bounds)
    if args.junit_xml is not None:
        write_junit_xml(checks, args.junit_xml)
    exceeded = [c for c in checks if not c.holds]
    out = sys.stderr if args.junit_xml is not None and str(args.junit_xml) == "-" else sys.stdout
    if args.json:
        print(json.dumps({"bounds": str(args.bounds), "recordings": len(recordings), "checks": len(checks),
                          "exceeded": len(exceeded), "results": [c.as_dict() for c in checks]},
                         indent=2, allow_nan=False))
    else:
        checked = len({c.path for c in checks})
        print(checks_table(checks), file=out)
        print(f"\n{len(checks)} checks on {checked} of {len(recordings)} recordings: "
              + (f"{len(exceeded)} exceeded" if exceeded else "all hold"), file=out)
        for c in exceeded:
            print(f"EXCEEDED {printable(c.describe())}", file=out)
    return EXIT_EXCEEDED if exceeded else 0


def _summary(args, unreadable: dict) -> int:
    entries = run_summaries(load_each(args.paths, unreadable), progress=None)
    if not entries and unreadable:
        raise NoReadableRecording(f"no readable recording in {' '.join(args.paths)}")
    print(json.dumps(entries, indent=2, allow_nan=False) if args.json else terminal_table(entries))
    return 0


def _report(args, unreadable: dict) -> int:
    from analyze.report import write_report  # imports matplotlib: only for this command

    paths = write_report(load_each(args.paths, unreadable), args.out, progress=None, unreadable=unreadable)
    print(f"report: {paths['html']}, {paths['markdown']}, {paths['json']}")
    return 0


def has_display() -> bool:
    """Whether a native window can open here (on Linux: DISPLAY or WAYLAND_DISPLAY is set)."""
    return not sys.platform.startswith("linux") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _replay(args, unreadable: dict) -> int:
    if args.spawn and not has_display():  # a viewer spawned without one hangs or dies: refused before any work
        raise RecordingError("--spawn needs a display (neither DISPLAY nor WAYLAND_DISPLAY is set); write the .rrd "
                             "and open it where there is one (rerun OUT.rrd), or serve it: --serve-web")
    from analyze.replay import PREVIEW_SAMPLES, ReplayError, write_rrd  # imports rerun: only for this command

    recordings = load_each(args.paths, unreadable, most=PREVIEW_SAMPLES)  # a long run's samples stream as sent
    if not len(recordings):
        raise RecordingError(f"no recordings in {' '.join(args.paths)}")
    try:
        samples = write_rrd(recordings, args.rrd)
    except ReplayError as error:  # bad input, or an output that cannot be written (a full disk)
        if unreadable and not len(recordings):
            raise NoReadableRecording(str(error)) from None
        print(f"analyze: error: {one_line(error)}", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {args.rrd}: {len(recordings)} run(s), {samples} samples (open it with: rerun {args.rrd})", flush=True)
    if args.spawn or args.serve_web:
        try:
            _show(recordings, serve_web=args.serve_web)
        except KeyboardInterrupt:  # how serving ends; the .rrd is complete anyway
            pass
        except RuntimeError as error:  # the viewer went away (gRPC connection severed): the .rrd is complete
            print(f"analyze: error: the Rerun viewer: {one_line(error)}; {args.rrd} is complete", file=sys.stderr)
            return EXIT_USAGE
    return 0


def web_viewer_url(connect_to: str, port: int) -> str:
    """The address to open: the served web viewer, told (``?url=``) where the data is."""
    return f"http://localhost:{port}/?url={quote(connect_to, safe='')}"


def _show(recordings, serve_web: bool) -> None:
    """Stream the replay to a spawned native viewer (--spawn), or serve it to web viewers
    until Ctrl-C (--serve-web: a gRPC server holds the data, an HTTP server the viewer; the
    address to open is printed)."""
    import rerun as rr

    from analyze.replay import APPLICATION_ID, FLUSH_TIMEOUT_S, send_recordings

    rr.init(application_id=APPLICATION_ID, default_enabled=True, strict=True)
    rec = rr.get_global_data_recording()
    if serve_web:
        connect_to = rec.serve_grpc(grpc_port=GRPC_PORT)
        rr.serve_web_viewer(web_port=WEB_PORT, open_browser=False, connect_to=connect_to)
        print(f"serving the replay: open {web_viewer_url(connect_to, WEB_PORT)} in a browser (Ctrl-C to stop)",
              flush=True)
    else:
        viewer = Path(sys.executable).with_name("rerun")  # rerun-sdk's, even if its folder is not on PATH
        rr.spawn(recording=rec, executable_path=str(viewer) if viewer.exists() else None)
    send_recordings(rec, recordings)  # the blueprint included
    rec.flush(timeout_sec=FLUSH_TIMEOUT_S)  # bounded: a viewer that never came up must not hang the command
    while serve_web:  # until Ctrl-C
        time.sleep(1.0)


def main(argv: list[str] | None = None) -> int:
    unreadable: dict[Path, str] = {}  # summary, report and replay skip a bad file, named here, and go on
    try:
        args = build_parser().parse_args(argv)
        if args.command == "check":
            return _check(args)
        code = {"summary": _summary, "report": _report, "replay": _replay}[args.command](args, unreadable)
    except NoReadableRecording:  # each file's own line says it all
        _name_unreadable(unreadable, "error")
        return EXIT_USAGE
    except (RecordingError, OutputError, BoundsError) as error:
        _name_unreadable(unreadable)
        print(f"analyze: error: {one_line(error)}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:  # `analyze summary ... | head`: the reader has seen enough
        sys.stdout = None
        return 0
    except KeyboardInterrupt:  # the report and the replay write under temporary names: nothing is half-written
        print("analyze: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    _name_unreadable(unreadable)
    return EXIT_SOME_UNREADABLE if unreadable and code == 0 else code


def _name_unreadable(unreadable: dict[Path, str], what: str = "skipped") -> None:
    for error in unreadable.values():  # each message names its file
        print(f"analyze: {what}: {one_line(error)}", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
