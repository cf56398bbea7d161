"""``simulate``: run a model under a formulation and record it to MCAP.

    simulate pendulum --v0 2 --rtol 1e-8 --out recordings/swing.mcap
    simulate vehicle --formulation acceleration
    simulate study --models pendulum,vehicle
    simulate sweep examples/sweep.toml --out recordings/sweep
    simulate model examples/spherical_pendulum.py --length 2 --out swing.mcap
    simulate models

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

from analyze.output import CommandParser, one_line
from analyze.text import REASON_WIDTH, shorten
from simulate.backends import BACKENDS, REFERENCE
from simulate.errors import Interrupted, UsageError, positive_number
from simulate.formulations import FORMULATIONS
from simulate.models import MODELS, get_model, loader
from simulate.run import ATOL_PER_RTOL, Run, check, record  # light: the integrators load when a run starts
from simulate.side_by_side import DURATION as SIDE_BY_SIDE_DURATION, SIDE_BY_SIDE_DIR
from simulate.study import LONG_STUDY_DIR, RECORDINGS_DIR, STUDY_DIR, replacing, study_runs

EXIT_USAGE, EXIT_FAILED, EXIT_INTERRUPTED = 2, 3, 130


def build_parser() -> argparse.ArgumentParser:
    parser = CommandParser(prog="simulate", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True, parser_class=CommandParser)
    for model in MODELS.values():
        sub = commands.add_parser(model.name, help=model.summary, description=_model_description(model),
                                  formatter_class=argparse.RawDescriptionHelpFormatter)
        _add_model_options(sub, model)
    user = commands.add_parser("model", help="run the model declared in a file (or provided by a package)",
                               description="Run the model a file declares (MODEL = Mechanism(...), see "
                               "docs/models.md), or one an installed package provides; then its parameters, "
                               "initial state and run options as for a built-in model (simulate model PATH.py -h).")
    user.add_argument("model", metavar="PATH.py|NAME", help="the declaration file, or an installed model's name")
    user.add_argument("options", nargs=argparse.REMAINDER, help="--<parameter> VALUE ..., run options")
    commands.add_parser("models", help="list every model: built-in and installed (entry points driftlab.models)")
    study = commands.add_parser("study", help=f"every model x formulation x a tolerance ladder, into {STUDY_DIR}/",
                                description=f"Run the study: every model (built-in, or --models) under every "
                                "formulation that applies to it, over a tolerance ladder, into one folder of recordings "
                                f"(default {STUDY_DIR}/, replaced as a whole once the study is done); then "
                                "`analyze report FOLDER --out DIR` writes its drift report. --long: the conservative "
                                "models over 10^4 s at matched cost instead. Exit codes: 0 done (a run that fails is "
                                "recorded as such: the study's velocity-naive runs fail by design), 2 bad input, 130 "
                                "interrupted (the folder is left as it was).")
    study.add_argument("--out", type=Path, default=STUDY_DIR, help=f"output folder (default {STUDY_DIR}, with --long "
                       f"{LONG_STUDY_DIR}, with --side-by-side {SIDE_BY_SIDE_DIR}), replaced as a whole when the study "
                       "is done")
    study.add_argument("--models", type=_model_list, metavar="NAME,...",
                       help=f"the models to study: names or model files (default every built-in: {','.join(MODELS)}; "
                       "with --side-by-side: the driftlab declarations of the MJCF file's mechanism)")
    study.add_argument("--long", action="store_true", help="instead: the conservative models over 10^4 s under every "
                       "formulation at matched cost (docs/structure-preserving.md)")
    study.add_argument("--side-by-side", type=Path, metavar="MODEL.xml", help="instead: MuJoCo on this MJCF file (its "
                       "integrators, timesteps, default and stiff solref) beside driftlab's formulations on the "
                       "declarations --models names, which declare its mechanism (docs/mujoco.md)")
    study.add_argument("--duration", type=float, metavar="SECONDS", help="with --long: the horizon (default 1e4); with "
                       f"--side-by-side: the horizon (default {SIDE_BY_SIDE_DURATION:g})")
    study.add_argument("--workers", type=int, metavar="N", help="worker processes (default: every core; 1: every "
                       "run in this process, one after the other)")
    sweep = commands.add_parser("sweep", help="a grid of runs from a TOML file, in parallel (local cores or Dask)",
                                description="Run a grid of runs (lists in the TOML file are axes) into DIR, one "
                                "recording per point plus the index sweep.json. Exit codes: 0 every point ok, 2 bad "
                                "input (nothing written), 3 some points failed (recorded as such).")
    sweep.add_argument("config", type=Path, help="the sweep's TOML file (see docs/sweeps.md)")
    sweep.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder: recordings + sweep.json")
    sweep.add_argument("--workers", type=int, metavar="N", help="local worker processes (default: every core)")
    sweep.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask distributed cluster instead")
    mj = commands.add_parser("mujoco", help="run an MJCF model in MuJoCo and record it (pip install 'driftlab[mujoco]')",
                             description="Run MODEL.xml in MuJoCo from its default state (mj_resetData) and record "
                             "every step: qpos, qvel, every equality's violation, the equality forces, quaternion "
                             "norms, the energy where the model enables it (docs/mujoco.md). Exit codes: 0 done, 2 bad "
                             "input (nothing written), 3 MuJoCo diverged (recorded, status failed).")
    mj.add_argument("model", type=Path, metavar="MODEL.xml", help="the MJCF file")
    mj.add_argument("--duration", type=float, default=10.0, metavar="SECONDS", help="simulated time (default 10)")
    mj.add_argument("--timestep", type=float, metavar="SECONDS", help="MuJoCo's timestep (default: the model's)")
    mj.add_argument("--integrator", choices=["Euler", "RK4", "implicit", "implicitfast"],
                    help="MuJoCo's integrator (default: the model's)")
    mj.add_argument("--out", type=Path, metavar="PATH", help=f"the MCAP file (default {RECORDINGS_DIR}/<model>-mujoco.mcap)")
    mj.add_argument("--overwrite", action="store_true", help="replace the file at the output path if there is one")
    mj.add_argument("--scene", action="store_true", help="also record /<model>/scene: foxglove.SceneUpdate messages "
                    "of the bodies, sites and anchors in 3D (at most 30 per simulated second; docs/foxglove.md)")
    return parser


SOURCE_MODELS = ("pendulum", "vehicle")  # the source text's models: their defaults are its runs


def _model_description(model) -> str:
    defaults = f"rtol {model.default_rtol:g}, atol {model.default_atol:g}, {model.default_duration:g} s"
    return (f"{model.summary}.\n\n" + (f"Defaults reproduce the source's run: {defaults}." if model.name in SOURCE_MODELS
                                       else f"Defaults: {defaults}.") +
            ("\nThe vehicle's atol is the source's with its misprinted heading tolerance 10^(8) "
             "corrected to 1e-8." if model.name == "vehicle" else ""))


def _add_model_options(sub, model) -> None:
    """A model's parameters, initial state and the run options, as options of ``sub``."""
    physics = sub.add_argument_group("model parameters")
    for prm in model.parameters:
        physics.add_argument(f"--{prm.name.replace('_', '-')}", dest=f"parameter.{prm.name}", type=float, metavar="VALUE",
                             help=f"{prm.help} (default {prm.default:g})")
    whose = "the source's start; " if model.name in SOURCE_MODELS else ""
    initial = sub.add_argument_group(f"initial state (default: {whose}shown for the parameters' defaults, which it "
                                     "follows; must satisfy the constraints)")
    units = dict((model.description or {}).get("units", {}))
    q0, v0 = model.initial_state(tuple(prm.default for prm in model.parameters))
    for name, value in zip(model.state_names, [*q0, *v0]):
        unit = f" [{units[name]}]" if units.get(name) else ""
        initial.add_argument(f"--{name}0", dest=f"initial.{name}", type=float, metavar="VALUE",
                             help=f"initial {name}{unit} (default {float(value):.6g})")
    _add_run_options(sub, model)


def _model_list(text: str) -> list[str]:
    names = [name.strip() for name in text.split(",") if name.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"no model named in {text!r}")
    return names


def _add_run_options(sub, model) -> None:
    """The run options of ``model``: only the formulations that apply to it (no ggl without a
    ``phi``) and only their options, so that the help offers nothing the run would refuse."""
    formulations = {name: cls for name, cls in FORMULATIONS.items() if not cls.refusal(model)}
    run = sub.add_argument_group("formulation and solver")
    run.add_argument("--formulation", default="acceleration", metavar="NAME",
                     help="; ".join(f"{name}: {cls.summary}" for name, cls in formulations.items()))
    options = {opt.name: opt for cls in formulations.values() for opt in cls.options}
    for opt in options.values():
        run.add_argument(f"--{opt.name.replace('_', '-')}", dest=f"option.{opt.name}",
                         type=str if opt.choices else float, choices=opt.choices or None,
                         metavar="|".join(opt.choices) or "VALUE", help=f"{opt.help} (default {opt.default})")
    run.add_argument("--backend", metavar="NAME", help=_backends_help(formulations))
    run.add_argument("--method", metavar="NAME", help=_methods_help(formulations))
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
    out.add_argument("--scene", action="store_true",
                     help=f"also record /{model.name}/scene: foxglove.SceneUpdate messages of the mechanism (at most "
                     "30 per simulated second), for Foxglove's 3D panel (docs/foxglove.md)")
    out.add_argument("--rerun", action="store_true",
                     help="also stream the run live to a spawned Rerun viewer as it is computed")
    out.add_argument("--timing", action="store_true",
                     help="record the wall time too (the file then differs between identical runs)")


def _backends_help(formulations: dict) -> str:
    """Every registered backend that runs one of ``formulations``: its name, what it is, and
    which of them it runs where that is not all of its kind."""
    kinds = {cls.kind for cls in formulations.values()}
    entries = []
    for name, backend in BACKENDS.items():
        if backend.kind not in kinds:
            continue
        runs = [formulation for formulation, cls in formulations.items() if cls.kind == backend.kind and
                (backend.formulations is None or formulation in backend.formulations)]
        if runs:
            which = "" if backend.formulations is None else f"; runs {', '.join(runs)}"
            entries.append(f"{name} ({backend.summary}{which})")
    return "; ".join(entries)


def _methods_help(formulations: dict) -> str:
    """The reference backends' methods (the others' are among them), by the formulations' kind."""
    entries = []
    for kind in REFERENCE:
        names = [formulation for formulation, cls in formulations.items() if cls.kind == kind]
        if names:
            backend = BACKENDS[REFERENCE[kind]]
            entries.append(f"{', '.join(backend.methods)} for {', '.join(names)} (default {backend.default_method})")
    return "integrator: " + "; ".join(entries)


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
        self.signal_name, self.stopped_at_once = "", False

    def __enter__(self):
        self.signal_name = ""
        self.stopped_at_once = False  # a KeyboardInterrupt of ours was raised, wherever it landed
        self._previous = {signum: signal.signal(signum, handler) for signum, handler in
                          ((signal.SIGINT, self._handle), (signal.SIGTERM, self._handle), (signal.SIGALRM, self._overdue))}
        return self

    def __exit__(self, *exc):
        signal.setitimer(signal.ITIMER_REAL, 0)
        for signum, handler in self._previous.items():  # main() may run inside another program
            signal.signal(signum, handler)

    def _handle(self, signum, frame):
        if self.signal_name and signum == signal.SIGINT:
            self._at_once()
        self.signal_name = signal.Signals(signum).name
        signal.setitimer(signal.ITIMER_REAL, self.GRACE_S)  # cancelled by the safe point, if one comes in time

    def _overdue(self, signum, frame):
        self._at_once()

    def _at_once(self):
        self.stopped_at_once = True
        raise KeyboardInterrupt

    def check(self, t: float) -> None:
        if self.signal_name:
            signal.setitimer(signal.ITIMER_REAL, 0)  # the safe point came: the recording is completed
            raise Interrupted(self.signal_name)


STOP = _StopRequest()


def _record_with_progress(run: Run, path: Path, timing: bool = False, live=None, scene: bool = False):
    from tqdm import tqdm  # imported for a run, not for --help

    duration = run.duration or get_model(run.model).default_duration
    with tqdm(total=duration, unit="s", desc=path.name, leave=False, disable=None,
              bar_format="{desc}: {percentage:3.0f}%|{bar}| t={n:.3g}/{total:g} s [{elapsed}]") as bar:
        def on_progress(t):
            bar.update(t - bar.n)
            STOP.check(t)
        return record(run, path, timing=timing, on_progress=on_progress, also=live.write if live else None,
                      scene=scene, overwrite=True)  # _run_one asked for --overwrite


def _check_display() -> None:
    """Without a display a spawned viewer only prints errors for many seconds: say so at once."""
    if not sys.platform.startswith("linux"):
        return
    then = "record the run, then replay it: analyze replay FILE.mcap --rrd FILE.rrd --serve-web"
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        raise UsageError(f"--rerun needs a display (neither DISPLAY nor WAYLAND_DISPLAY is set); {then}")
    unreachable = _unreachable_display()
    if unreachable:
        raise UsageError(f"--rerun needs a display: {unreachable}; {then}")


def _unreachable_display() -> str:
    """Why neither the Wayland nor the X display named in the environment answers (the
    viewer would stall 20 s, log many lines and exit 0), or "" if one does."""
    import socket

    reasons = []
    wayland = os.environ.get("WAYLAND_DISPLAY")
    if wayland:
        path = Path(os.environ.get("XDG_RUNTIME_DIR", "/run/user")) / wayland if "/" not in wayland else Path(wayland)
        if path.is_socket():
            return ""
        reasons.append(f"WAYLAND_DISPLAY={wayland}: no socket at {path}")
    display = os.environ.get("DISPLAY")
    if display:
        host, _, rest = display.rpartition(":")
        number = rest.split(".")[0]
        if not number.isdigit():
            return ""  # a form not parsed here (launchd's, say): let the viewer try
        try:
            if host in ("", "unix") or host.startswith("/"):
                with socket.socket(socket.AF_UNIX) as connection:
                    connection.settimeout(1.0)
                    connection.connect(f"/tmp/.X11-unix/X{number}")
            else:
                socket.create_connection((host, 6000 + int(number)), timeout=1.0).close()
            return ""
        except OSError as error:
            reasons.append(f"DISPLAY={display} does not answer ({error.strerror or error})")
    return "; ".join(reasons)


def _live_viewer(run: Run):
    """A spawned Rerun viewer fed with the run's rows as they come (--rerun)."""
    from simulate.live import LiveRerun  # imports rerun: only when asked for

    model = get_model(run.model)
    parameters = {prm.name: float(run.parameters.get(prm.name, prm.default)) for prm in model.parameters}
    try:
        return LiveRerun(model.name, model.fields, f"{run.formulation} rtol={run.rtol or model.default_rtol:g}",
                         parameters=parameters, description=model.description)
    except ValueError as error:  # a model the replay cannot draw: refused before anything is written
        raise UsageError(f"--rerun: {error}") from None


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
        outcome = _record_with_progress(run, path, timing=args.timing, live=live, scene=args.scene)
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


def _run_user_model(args) -> int:
    """``simulate model PATH.py|NAME [options]``: the options are those of the model it names."""
    model = get_model(args.model)
    parser = CommandParser(prog=f"simulate model {args.model}", description=f"{model.summary}.")
    try:
        _add_model_options(parser, model)
    except argparse.ArgumentError as error:  # a parameter named like a run option (--duration, --omega)
        raise UsageError(f"{args.model}: model {model.name!r}: {error}; rename the parameter") from None
    options = parser.parse_args(args.options)
    options.command = args.model  # the model, as Run names it
    return _run_one(options)


def _list_models() -> int:
    """``simulate models``: every model with its summary and where it comes from."""
    rows = [(model.name, model.summary, "built-in") for model in MODELS.values()]
    broken = 0
    for name, point in loader.entry_points().items():
        try:
            rows.append((name, loader.load_entry_point(point).summary, f"entry point {point.value}"))
        except UsageError as error:
            print(f"simulate: error: {one_line(str(error))}", file=sys.stderr)
            broken += 1
    width = max(len(name) for name, _, _ in rows)
    for name, summary, origin in rows:
        print(f"{name:<{width}}  {summary} ({origin})")
    return EXIT_USAGE if broken else 0


def _run_study(args) -> int:
    if args.side_by_side is not None:
        return _run_side_by_side(args)
    if args.duration is not None and not args.long:
        raise UsageError("--duration goes with --long or --side-by-side (the default study's horizons are fixed)")
    if args.long:
        from simulate.long_study import LONG_DURATION, long_study_runs

        duration = LONG_DURATION if args.duration is None else positive_number("duration", args.duration, (1.0, 1e7))
        print("study: matching the cost of every formulation (short probe runs)...", file=sys.stderr)
        runs = long_study_runs(duration)
    else:
        runs = study_runs(args.models or list(MODELS))
    if args.long and args.out == Path(STUDY_DIR):  # the default: the long study has a folder of its own
        args.out = Path(LONG_STUDY_DIR)
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    try:
        with replacing(args.out) as folder:
            if args.workers == 1:
                failed = _study_here(runs, folder)
            else:
                failed = _study_on_workers(runs, folder, args.workers)
    except Interrupted as stop:
        print(f"study: {stop}; {args.out}/ is left as it was", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(f"study: {len(runs)} runs recorded in {args.out}/ ({failed} failed, recorded as such)")
    return 0


def _run_side_by_side(args) -> int:
    """``simulate study --side-by-side MODEL.xml --models DECLARATION.py``: MuJoCo's runs one
    after the other here (each a fraction of a second), then driftlab's as the study runs them."""
    from simulate import side_by_side

    if args.long:
        raise UsageError("--side-by-side and --long are two different studies: give one")
    if not args.models:
        raise UsageError(f"--side-by-side {args.side_by_side}: give the driftlab declaration of the same mechanism "
                         "with --models PATH.py (examples/four_bar.py declares examples/four-bar.xml's)")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers must be >= 1, got {args.workers}")
    duration = (side_by_side.DURATION if args.duration is None
                else positive_number("duration", args.duration, (1e-3, 1e5)))
    mechanism = side_by_side.check_mechanism(args.side_by_side, args.models)
    mujoco_runs = side_by_side.mujoco_runs(args.side_by_side, duration)
    runs = side_by_side.driftlab_runs(args.models, duration)
    out = Path(SIDE_BY_SIDE_DIR) if args.out == Path(STUDY_DIR) else args.out
    failed = 0
    try:
        with replacing(out) as folder:
            for settings, filename in mujoco_runs:
                STOP.check(0.0)
                recorder = side_by_side.record_mujoco(args.side_by_side, settings, folder / filename)
                if recorder.status != "ok":
                    print(f"{filename}: {recorder.status}: {recorder.reason[:100]}", file=sys.stderr)
                    failed += 1
            failed += _study_here(runs, folder) if args.workers == 1 else _study_on_workers(runs, folder, args.workers)
    except Interrupted as stop:
        print(f"study: {stop}; {out}/ is left as it was", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(f"study: {mechanism}: {len(mujoco_runs)} MuJoCo runs and {len(runs)} driftlab runs recorded in {out}/ "
          f"({failed} failed, recorded as such); analyze report {out}/ --out report/ shows them side by side")
    return 0


def _study_here(runs: list, folder: Path) -> int:
    """The study's runs one after the other in this process; the number that failed."""
    from tqdm import tqdm

    failed = 0
    for run, filename in tqdm(runs, desc="study", unit="run", disable=None):
        outcome = record(run, folder / filename, on_progress=STOP.check)
        if outcome.status == "interrupted":
            raise Interrupted(outcome.reason)
        if outcome.status != "ok":
            tqdm.write(f"{filename}: {outcome.status}: {shorten(outcome.reason, REASON_WIDTH)}", file=sys.stderr)
            failed += 1
    return failed


def _study_on_workers(runs: list, folder: Path, workers: int | None) -> int:
    """The study's runs on the sweep's process pool (``workers``, default every core); the
    number that failed. A signal stops it at once: the study is then discarded whole, so
    the runs in flight need not finish."""
    from simulate import sweep

    STOP.check(0.0)  # a signal while the study was being set up: stop here, before any worker starts
    previous = {signum: signal.signal(signum, _stop_at_once) for signum in (signal.SIGINT, signal.SIGTERM)}
    try:
        entries = sweep.run_sweep([sweep.Point(run, filename) for run, filename in runs], folder, workers=workers,
                                  label="study")
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    (folder / sweep.INDEX).unlink()  # a study's folder holds its recordings only, as a study run here makes it
    return sum(entry["status"] != "ok" for entry in entries)


def _stop_at_once(signum, frame):
    raise Interrupted(f"interrupted by {signal.Signals(signum).name}")


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
        if args.command == "sweep":
            from simulate import sweep  # (and Dask) imported only for a sweep
            return sweep.command(args.config, args.out, args.workers, args.scheduler)
        if args.command == "models":
            return _list_models()
        if args.command == "mujoco":
            from simulate.mujoco import command  # imports mujoco: only for this command
            return command(args)
        with STOP:
            try:
                if args.command == "model":
                    return _run_user_model(args)
                return _run_study(args) if args.command == "study" else _run_one(args)
            except Exception:
                # our KeyboardInterrupt, turned into another error by the C code it landed in
                # (an extension module's initialization answers ImportError)
                if STOP.stopped_at_once:
                    raise KeyboardInterrupt from None
                raise
    except UsageError as error:
        print(f"simulate: error: {one_line(str(error))}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("simulate: interrupted at once; nothing written", file=sys.stderr)
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
