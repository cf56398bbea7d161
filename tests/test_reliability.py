"""What happens when things go wrong: bad input of any kind, numerical trouble, signals,
killed processes. Nothing may end in a traceback or lose a recording."""

import dataclasses
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import analyze
from simulate import Run, UsageError, record
from simulate import cli as simulate_cli
from simulate.models import MODELS
from simulate.run import _Prepared

PENDULUM = MODELS["pendulum"]

# -- input validation, property-based ---------------------------------------------------------

anything = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**30, 10**30),
                     st.text(max_size=8), st.none())


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(model=st.sampled_from(sorted(MODELS)), name=st.sampled_from(["length", "mass", "g", "v0", "wheelbase",
                                                                      "drag", "steer_mean", "drive_force",
                                                                      "bogus"]),
       value=anything)
def test_any_parameter_value_is_either_accepted_within_limits_or_refused_with_a_named_error(model, name, value):
    try:
        prepared = _Prepared(Run(model=model, parameters={name: value}))
    except UsageError as error:
        message = str(error)
        assert "\n" not in message and name in message
        return
    accepted = dict(zip((prm.name for prm in prepared.model.parameters), prepared.p))[name]
    assert math.isfinite(accepted) and abs(accepted) <= 1e6 and accepted == float(value)


@settings(max_examples=300, deadline=None)
@given(rtol=anything, atol=anything, duration=anything, sample_dt=anything, method=st.text(max_size=6),
       formulation=st.sampled_from(["acceleration", "velocity", "ggl", "projection", "nope"]))
def test_any_solver_setting_is_either_accepted_within_limits_or_refused(rtol, atol, duration, sample_dt, method,
                                                                       formulation):
    run = Run(model="pendulum", rtol=rtol, atol=atol, duration=duration, sample_dt=sample_dt,
              method=method or None, formulation=formulation)
    try:
        prepared = _Prepared(run)
    except UsageError as error:
        assert "\n" not in str(error)
        return
    assert 1e-13 <= prepared.rtol <= 0.1 and 0 < prepared.atol and 0 < prepared.duration <= 1e7
    assert prepared.sample_dt is None or prepared.duration / prepared.sample_dt <= 1e8


option_values = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text(max_size=6))


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(model=st.sampled_from(sorted(MODELS)),
       # (--sample-dt is left to the test above: a valid tiny one means a long run, not a bug)
       option=st.sampled_from(["--length", "--mass", "--g", "--v0", "--wheelbase", "--drag", "--x0", "--vy0",
                               "--rtol", "--atol", "--formulation", "--method", "--omega", "--on-singular",
                               "--nonsense"]),
       value=option_values)
# found by this test: an atol whose error scale makes the first-step rule's squares overflow
# (the rule gave 0, and scipy raised), and the steps' exact sums meet an infinity
@example(model="vehicle", option="--atol", value="3.7675543512075017e-233")
@example(model="double-pendulum", option="--atol", value="3.7675543512075017e-233")
def test_the_cli_answers_any_option_with_an_exit_code_and_at_most_one_line(model, option, value, tmp_path,
                                                                          capsys):
    # a folder per call: hypothesis may call with the same arguments twice (a replayed
    # failure), and a single run never replaces a recording
    out = Path(tempfile.mkdtemp(dir=tmp_path)) / "run.mcap"
    try:
        code = simulate_cli.main([model, f"{option}={value}", "--duration", "0.001", "--out", str(out)])
    except SystemExit as stop:  # argparse's own refusals
        code = stop.code
    captured = capsys.readouterr()
    assert code in (0, 2, 3)
    if code == 2:
        assert captured.err.count("\n") == 1 and "Traceback" not in captured.err
        assert not out.exists()


# -- numerical failures --------------------------------------------------------------------------

def test_a_singular_system_fails_with_the_reason_and_exit_code_3(cli, tmp_path):
    out = tmp_path / "run.mcap"
    result = cli("simulate", "vehicle", "--formulation", "velocity-naive", "--out", str(out))
    assert result.returncode == 3 and "singular" in result.stderr
    assert analyze.load(out).status == "failed"


@pytest.mark.parametrize("formulation", ["acceleration", "velocity"])
def test_a_non_finite_state_stops_the_run(formulation):
    """A model whose forces turn NaN at t = 0.3 (as an overflow would): the run stops there
    with the reason, and no NaN reaches the samples."""
    from simulate.formulations import get_formulation
    from simulate.run import BACKENDS, DEFAULT_BACKEND

    def blows_up(t, q, v, p):
        return PENDULUM.forces(t, q, v, p) * (np.nan if t > 0.3 else 1.0)

    model = dataclasses.replace(PENDULUM, forces=blows_up)
    p = model.parameter_vector({})
    cls = get_formulation(formulation)
    samples = []
    outcome = BACKENDS[DEFAULT_BACKEND[cls.kind]].integrate(
        cls(model, p), model.consistent_initial_state(p, {}), 1.0, method=None or ("IDA" if cls.kind == "dae" else "RK45"),
        rtol=1e-6, atol=1e-9, on_samples=lambda t, y: samples.append(y))
    assert outcome.status == "failed"
    assert any(words in outcome.reason for words in ("not finite", "gave up", "IDA failed"))
    states = np.concatenate(samples)
    assert np.all(np.isfinite(states)) and len(states) > 1


def test_a_slack_cable_is_flagged_not_failed(cli, tmp_path):
    """V0 = 5 swings above the horizontal (k = 0.8): the tension of a real cable would
    turn negative near the top of each swing."""
    out = tmp_path / "swing.mcap"
    result = cli("simulate", "pendulum", "--v0", "5", "--duration", "3", "--rtol", "1e-9", "--atol", "1e-6",
                 "--out", str(out))
    assert result.returncode == 0
    assert "warning: R < 0 during t = 0.5" in result.stderr and "slack" in result.stderr
    recording = analyze.load(out)
    assert recording.status == "ok"
    intervals = eval(recording.metadata["negative.R"])  # JSON of [[t0, t1], ...]
    assert len(intervals) == 2
    for start, end in intervals:
        inside = recording.data[(recording.data.t >= start) & (recording.data.t <= end)]
        assert (inside.R < 0).all()
    # the closed form: R = m (v^2/l + g cos theta) = m g (3 cos theta - 2 + V0^2/(g l)) < 0 where
    # cos theta < (2 - V0^2/(g l)) / 3; the flagged samples are exactly those
    y = recording.data.y.to_numpy()  # cos theta = y / l
    assert ((recording.data.R < 0).to_numpy() == (y < (2 - 25 / 9.81) / 3)).mean() > 0.99


def test_a_swing_below_the_horizontal_is_not_flagged(tmp_path):
    outcome = record(Run(model="pendulum", parameters={"v0": 3.0}, rtol=1e-9, atol=1e-12), tmp_path / "r.mcap")
    assert outcome.warnings == [] and "negative.R" not in analyze.load(tmp_path / "r.mcap").metadata


# -- interruptions and killed processes ------------------------------------------------------------

LONG_RUN = ["pendulum", "--duration", "100000", "--rtol", "1e-10", "--atol", "1e-13"]


def start_long_run(out, *extra):
    return subprocess.Popen([sys.executable, "-m", "simulate.cli", *LONG_RUN, *extra, "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_temporary(folder, timeout=60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = [p for p in folder.iterdir() if p.name.endswith(".tmp")]
        if found and found[0].stat().st_size > 0:
            return found[0]
        time.sleep(0.05)
    raise AssertionError("the run never started writing")


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
@pytest.mark.parametrize("backend", ["scipy", "cyrk"])  # cyrk: one compiled call, on a thread of its own
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_completes_the_recording_as_interrupted(signum, backend, tmp_path):
    out = tmp_path / "long.mcap"
    process = start_long_run(out, "--backend", backend)
    try:
        wait_for_temporary(tmp_path)
        time.sleep(1.0 if backend == "scipy" else 3.0)  # cyrk: after its kernel has loaded (~1 s), within its solve
        process.send_signal(signum)
        _, stderr = process.communicate(timeout=60)
    finally:
        process.kill()
    assert process.returncode == 130, stderr
    assert "interrupted" in stderr and "Traceback" not in stderr
    recording = analyze.load(out)
    assert recording.status == "interrupted" and signal.Signals(signum).name in recording.reason
    assert len(recording.data) > 10 and 0 < recording.data["t"].iloc[-1] < 100000
    assert [p.name for p in tmp_path.iterdir()] == ["long.mcap"]


def test_sigkill_leaves_no_file_at_the_output_path_and_the_next_run_cleans_up(tmp_path):
    out = tmp_path / "long.mcap"
    process = start_long_run(out)
    try:
        leftover = wait_for_temporary(tmp_path)
        os.kill(process.pid, signal.SIGKILL)
        process.wait(timeout=30)
    finally:
        process.kill()
    assert not out.exists() and leftover.exists()
    record(Run(model="pendulum", duration=1.0), out)
    assert not leftover.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["long.mcap"]


@pytest.mark.parametrize("how", ["failed", "interrupted"])
def test_an_existing_recording_survives_a_run_that_does_not_finish(how, tmp_path):
    out = tmp_path / "run.mcap"
    record(Run(model="pendulum", duration=1.0), out)
    before = out.read_bytes()
    if how == "failed":
        outcome = record(Run(model="pendulum", formulation="velocity-naive"), out, overwrite=True)
    else:
        def stop_at_once(t):
            from simulate.errors import Interrupted
            raise Interrupted("SIGTERM")
        outcome = record(Run(model="pendulum", duration=5.0), out, on_progress=stop_at_once, overwrite=True)
    assert outcome.status == how
    assert out.read_bytes() == before
    assert outcome.path == tmp_path / f"run.{how}.mcap" and analyze.load(outcome.path).status == how
