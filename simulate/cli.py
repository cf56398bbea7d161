"""``simulate``: run a model under a formulation and record it to MCAP.

    simulate pendulum --v0 2 --rtol 1e-8 --out recordings/swing.mcap
    simulate vehicle --formulation acceleration
    simulate study
    simulate sweep examples/sweep.toml --out recordings/sweep

Exit codes: 0 done; 2 bad input, an output file that exists (without ``--overwrite``) or
one that cannot be written (a full disk): nothing written; 3 the numerics failed (the
recording is written, with status ``failed`` and the reason); 130 interrupted by SIGINT or
SIGTERM (the recording is completed with the samples so far, status ``interrupted``; if
the run reaches no safe point within a second, or at a second Ctrl-C, nothing is written).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path

from simulate.backends import SCIPY_METHODS as METHODS
from simulate.errors import Interrupted, UsageError
from simulate.formulations import FORMULATIONS
from simulate.models import MODELS
from simulate.run import ATOL_PER_RTOL, Run, check, record  # light: the integrators load when a run starts
from simulate.study import RECORDINGS_DIR, STUDY_DIR, replacing, study_runs

EXIT_USAGE, EXIT_FAILED, EXIT_INTERRUPTED = 2, 3, 130


def one_line(message: str) -> str:
    """A message that stays on one line whatever the user typed into it."""
    return " ".join(message.splitlines())


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors on one line and without the usage block."""

    def error(self, message):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {one_line(message)}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="simulate", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for model in MODELS.values():
        sub = commands.add_parser(model.name, help=model.summary, description=_model_description(model),
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
        physics = sub.add_argument_group("model parameters")
        for prm in model.parameters:
            physics.add_argument(f"--{prm.name.replace('_', '-')}", dest=f"parameter.{prm.name}", type=float, metavar="VALUE",
                                 help=f"{prm.help} (default {prm.default:g})")
        initial = sub.add_argument_group("initial state (default: the source's; must satisfy the constraints)")
        for name in model.state_names:
            initial.add_argument(f"--{name}0", dest=f"initial.{name}", type=float, metavar="VALUE")
        _add_run_options(sub, model)
    study = commands.add_parser("study", help=f"every model x formulation x a tolerance ladder, into {STUDY_DIR}/")
    study.add_argument("--out", type=Path, default=STUDY_DIR,
                       help=f"output folder (default {STUDY_DIR}), replaced as a whole when the study is done")
    sweep = commands.add_parser("sweep", help="a grid of runs from a TOML file, in parallel (local cores or Dask)",
                                description="Run a grid of runs (lists in the TOML file are axes) into DIR, one "
                                "recording per point plus the index sweep.json. Exit codes: 0 every point ok, 2 bad "
                                "input (nothing written), 3 some points failed (recorded as such).")
    sweep.add_argument("config", type=Path, help="the sweep's TOML file (see docs/sweeps.md)")
    sweep.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder: recordings + sweep.json")
    sweep.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: every core)")
    sweep.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask distributed cluster instead")
    return parser


def _model_description(model) -> str:
    return (f"{model.summary}.\n\nDefaults reproduce the source's run: rtol {model.default_rtol:g}, "
            f"atol {model.default_atol:g}, {model.default_duration:g} s." +
            ("\nThe vehicle's atol is the source's with its misprinted heading tolerance 10^(8) "
             "corrected to 1e-8." if model.name == "vehicle" else ""))


def _add_run_options(sub, model) -> None:
    run = sub.add_argument_group("formulation and solver")
    run.add_argument("--formulation", default="acceleration", metavar="NAME",
                     help="; ".join(f"{name}: {cls.summary}" for name, cls in FORMULATIONS.items()))
    options = {opt.name: opt for cls in FORMULATIONS.values() for opt in cls.options}
    for opt in options.values():
        run.add_argument(f"--{opt.name.replace('_', '-')}", dest=f"option.{opt.name}",
                         type=str if opt.choices else float, choices=opt.choices or None,
                         metavar="|".join(opt.choices) or "VALUE", help=f"{opt.help} (default {opt.default})")
    run.add_argument("--backend", metavar="NAME", help="scipy (the reference; the default for the explicit "
                     "formulations), cyrk (acceleration, baumgarte and velocity-naive compiled with numba, "
                     "integrated by CyRK's C++ RK23/RK45/DOP853: for long or tight-tolerance runs; its first "
                     "run on a machine compiles for a few seconds) or ida (the DAEs' default)")
    run.add_argument("--method", metavar="NAME", help=f"integrator: {', '.join(METHODS)} for the explicit "
                     "formulations (default RK45, like ode45); IDA for the DAEs (velocity, ggl)")
    run.add_argument("--rtol", type=float, metavar="VALUE", help=f"relative tolerance (default {model.default_rtol:g})")
    run.add_argument("--atol", type=float, metavar="VALUE", help=f"absolute tolerance (default: rtol x {ATOL_PER_RTOL:g} "
                     f"when --rtol is given, else {model.default_atol:g}; see docs/tolerances.md)")
    run.add_argument("--duration", type=float, metavar="VALUE", help=f"simulated time [s] (default {model.default_duration:g})")
    run.add_argument("--sample-dt", type=float, metavar="VALUE", help="record on a uniform grid of this step (from dense output) "
                                                      "instead of at every accepted step")
    out = sub.add_argument_group("output")
    out.add_argument("--out", type=Path, metavar="PATH", help=f"the MCAP file to write (default "
                     f"{RECORDINGS_DIR}/<run>.mcap, named after every setting that differs from the model's defaults)")
    out.add_argument("--overwrite", action="store_true", help="replace the file at the output path if there is one "
                     "(without it, an existing file is refused)")
    out.add_argument("--rerun", action="store_true",
                     help="also stream the run live to a spawned Rerun viewer as it is computed")
    out.add_argument("--timing", action="store_true",
                     help="record the wall time too (the file then differs between identical runs)")


def _run_from_args(args) -> Run:
    given = {key: value for key, value in vars(args).items() if value is not None}

    def group(prefix):
        return {key.split(".", 1)[1]: value for key, value in given.items() if key.startswith(prefix + ".")}

    return Run(model=args.command, parameters=group("parameter"), initial_state=group("initial"),
               formulation=args.formulation, formulation_options=group("option"), method=args.method,
               rtol=args.rtol, atol=args.atol, duration=args.duration, sample_dt=args.sample_dt,
               backend=args.backend)


class _StopRequest:
    """SIGINT and SIGTERM ask the run to stop at its next step, so that its recording is
    completed with the samples so far (status ``interrupted``). A second SIGINT stops at
    once (the temporary file is then removed and nothing is written), and so does a run
    that reaches no safe point within ``GRACE_S`` of the signal, whatever its solver does."""

    GRACE_S = 1.0

    def __init__(self):
        self.signal_name = ""

    def __enter__(self):
        self.signal_name = ""
        self._previous = {signum: signal.signal(signum, handler) for signum, handler in
                          ((signal.SIGINT, self._handle), (signal.SIGTERM, self._handle), (signal.SIGALRM, self._overdue))}
        return self

    def __exit__(self, *exc):
        signal.setitimer(signal.ITIMER_REAL, 0)
        for signum, handler in self._previous.items():  # main() may run inside another program
            signal.signal(signum, handler)

    def _handle(self, signum, frame):
        if self.signal_name and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.signal_name = signal.Signals(signum).name
        signal.setitimer(signal.ITIMER_REAL, self.GRACE_S)  # cancelled by the safe point, if one comes in time

    def _overdue(self, signum, frame):
        raise KeyboardInterrupt

    def check(self, t: float) -> None:
        if self.signal_name:
            signal.setitimer(signal.ITIMER_REAL, 0)  # the safe point came: the recording is completed
            raise Interrupted(self.signal_name)


STOP = _StopRequest()


def _record_with_progress(run: Run, path: Path, timing: bool = False, live=None):
    from tqdm import tqdm  # imported for a run, not for --help

    duration = run.duration or MODELS[run.model].default_duration
    with tqdm(total=duration, unit="s", desc=path.name, leave=False, disable=None,
              bar_format="{desc}: {percentage:3.0f}%|{bar}| t={n:.3g}/{total:g} s [{elapsed}]") as bar:
        def on_progress(t):
            bar.update(t - bar.n)
            STOP.check(t)
        return record(run, path, timing=timing, on_progress=on_progress, also=live.write if live else None)


def _check_display() -> None:
    """Without a display a spawned viewer only prints errors for many seconds: say so at once."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise UsageError("--rerun needs a display (neither DISPLAY nor WAYLAND_DISPLAY is set); record the run, "
                         "then replay it: analyze replay FILE.mcap --rrd FILE.rrd --serve-web")


def _live_viewer(run: Run):
    """A spawned Rerun viewer fed with the run's rows as they come (--rerun)."""
    from simulate.live import LiveRerun  # imports rerun: only when asked for

    model = MODELS[run.model]
    parameters = {prm.name: float(run.parameters.get(prm.name, prm.default)) for prm in model.parameters}
    return LiveRerun(model.name, model.fields, f"{run.formulation} rtol={run.rtol or model.default_rtol:g}",
                     parameters=parameters)


def _run_one(args) -> int:
    run = _run_from_args(args)
    check(run)  # before anything else: the default file name needs valid settings too
    path = args.out or Path(RECORDINGS_DIR) / run.default_filename()
    if path.exists() and not path.is_dir() and not args.overwrite:
        raise UsageError(f"{path} exists: give --overwrite to replace it, or another --out")
    live = None
    if args.rerun:
        _check_display()
        live = _live_viewer(run)
    try:
        outcome = _record_with_progress(run, path, timing=args.timing, live=live)
    finally:
        if live is not None:
            live.close()
    for warning in outcome.warnings:
        print(f"simulate: warning: {warning}", file=sys.stderr)
    if outcome.diagnosis and outcome.status == "ok":
        print(f"simulate: warning: {run.formulation}: {outcome.diagnosis}", file=sys.stderr)
    if outcome.status != "ok":
        print(f"simulate: {outcome.reason} (recorded in {outcome.path}, status {outcome.status!r})", file=sys.stderr)
        return EXIT_INTERRUPTED if outcome.status == "interrupted" else EXIT_FAILED
    steps = outcome.stats.get("steps")
    print(f"recorded {outcome.path}: " + (f"{steps} steps, " if steps is not None else "")
          + f"{outcome.stats['nfev']} evaluations")
    return 0


def _run_study(args) -> int:
    from tqdm import tqdm

    runs = study_runs()
    failed = 0
    try:
        with replacing(args.out) as folder:
            for run, filename in tqdm(runs, desc="study", unit="run", disable=None):
                outcome = record(run, folder / filename, on_progress=STOP.check)
                if outcome.status == "interrupted":
                    raise Interrupted(outcome.reason)
                if outcome.status != "ok":
                    tqdm.write(f"{filename}: {outcome.status}: {outcome.reason[:100]}...", file=sys.stderr)
                    failed += 1
    except Interrupted as stop:
        print(f"study: {stop}; {args.out}/ is left as it was", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(f"study: {len(runs)} runs recorded in {args.out}/ ({failed} failed, recorded as such)")
    return 0


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.command == "sweep":
            from simulate import sweep  # (and Dask) imported only for a sweep
            return sweep.command(args.config, args.out, args.workers, args.scheduler)
        with STOP:
            return _run_study(args) if args.command == "study" else _run_one(args)
    except UsageError as error:
        print(f"simulate: error: {one_line(str(error))}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("simulate: interrupted at once; nothing written", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
