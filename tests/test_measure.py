"""``analyze.measure`` works through a run block by block: its numbers are those of whole
columns (computed here with numpy, directly), its curves keep every peak, and what it
allocates stays a few blocks' size however long the run."""

import tracemalloc
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import analyze
from analyze import drift
from analyze.exact import exact_pendulum
from simulate.models import MODELS

PENDULUM = MODELS["pendulum"]  # the description a pendulum recording carries

LENGTH, MASS, G, V0 = 1.0, 1.0, 9.81, 1.0


def pendulum_run(samples: int, duration: float = 50.0) -> analyze.Recording:
    """A pendulum "recording" made here, not simulated: the exact motion, pushed off the circle
    by a growing, oscillating error, the tension off the exact one by a known amount."""
    t = np.linspace(0.0, duration, samples)
    exact = exact_pendulum(t, LENGTH, MASS, G, V0)
    error = 1e-6 * t**1.5 * np.cos(7 * t) ** 2
    x, y = exact["x"] * (1 + error), exact["y"] * (1 + error)
    vx, vy = exact["vx"] + 3e-7 * np.sin(t), exact["vy"]
    data = pd.DataFrame({"t": t, "x": x, "y": y, "vx": vx, "vy": vy, "R": exact["R"] + 1e-3 * np.sin(3 * t),
                         "position_residual": x**2 + y**2 - LENGTH**2, "velocity_residual": x * vx + y * vy,
                         "energy": 0.5 * MASS * (vx**2 + vy**2) - MASS * G * y})
    metadata = {"model": "pendulum", "status": "ok", "rtol": "1e-06", "initial.x": "0.0", "initial.y": "1.0",
                "initial.vx": repr(V0), "initial.vy": "0.0"}
    return analyze.Recording(path=Path("made.mcap"), model="pendulum", data=data, metadata=metadata,
                             parameters={"length": LENGTH, "mass": MASS, "g": G, "v0": V0},
                             model_description=analyze.describe(PENDULUM.description, PENDULUM.fields))


def test_blocks_give_the_numbers_of_whole_columns(monkeypatch):
    run = pendulum_run(100_003)
    monkeypatch.setattr(drift, "BLOCK", 997)  # blocks that straddle the buckets and the fit's rows
    found = analyze.measure(run)
    d = run.data
    # by hand, the terms in the order of the recorded formulas (sympy's), so that the numbers agree to the bit
    position = -LENGTH**2 + d["x"].to_numpy() ** 2 + d["y"].to_numpy() ** 2
    energy = -G * MASS * d["y"].to_numpy() + MASS * (d["vx"] ** 2 + d["vy"] ** 2).to_numpy() / 2
    for name, r in {"position_residual": position, "energy_drift": energy - energy[0]}.items():
        got = found.residuals[name]
        assert got["max"] == np.max(np.abs(r)) and got["final"] == r[-1]
        assert got["rms"] == pytest.approx(np.sqrt(np.mean(r**2)), rel=1e-12)
        assert got["growth"] == analyze.growth_law(d["t"], r)
        curve = found.curves[name]  # every bucket's largest |r|, at the bucket's last time
        starts = np.searchsorted(d["t"].to_numpy(), curve.t, side="right")[:-1]
        assert np.array_equal(curve.peak, np.maximum.reduceat(np.abs(r), np.concatenate([[0], starts])))
        assert curve.peak.max() == np.max(np.abs(r)) and 1000 < curve.t.size <= drift.PLOT_POINTS + 1
    assert found.residuals["position_residual"]["growth"].p == pytest.approx(1.5, abs=0.1)
    error = np.abs(d["R"].to_numpy() - exact_pendulum(d["t"], LENGTH, MASS, G, V0)["R"])
    tension = found.references["tension_error"]  # the description's reference: R against the closed form
    assert tension["max"] == pytest.approx(1e-3, rel=1e-6) and tension["max"] == error.max()
    assert tension["final"] == error[-1] and tension["field"] == "R" and tension["unit"] == "N"
    assert tension["relative"] == error.max() / np.max(np.abs(exact_pendulum(d["t"], LENGTH, MASS, G, V0)["R"]))
    assert found.reference_curves["tension_error"].peak.max() == error.max()
    assert all(value < 1e-12 for value in found.check.values()) and set(found.check) == {
        "position_residual", "velocity_residual", "energy"}


def test_maxima_by_horizon_are_those_of_the_samples_up_to_it(monkeypatch):
    """Up to 10 s, 100 s and the end (150 s: no duration recorded), block by block: max |r| of
    each drift measure and each residual over the largest its scale has been, by hand; a run
    set 1000 s that stopped at 150 s reached only 10 and 100 s."""
    run = pendulum_run(150_001, duration=150.0)
    monkeypatch.setattr(drift, "BLOCK", 997)
    found = analyze.measure(run).by_horizon
    d = {name: run.data[name].to_numpy() for name in run.data}
    energy = -G * MASS * d["y"] + MASS * (d["vx"] ** 2 + d["vy"] ** 2) / 2
    measures = {"position_residual": -LENGTH**2 + d["x"] ** 2 + d["y"] ** 2,
                "velocity_residual": d["x"] * d["vx"] + d["y"] * d["vy"], "energy_drift": energy - energy[0]}
    scales = {"position_residual": np.full(d["t"].size, LENGTH**2),
              "velocity_residual": LENGTH * np.sqrt(d["vx"] ** 2 + d["vy"] ** 2)}
    assert [h["t"] for h in found] == [10.0, 100.0, 150.0]
    for measured in found:
        upto = d["t"] <= measured["t"] * (1 + 1e-9)
        assert measured["max"] == {name: np.max(np.abs(r[upto])) for name, r in measures.items()}
        assert measured["scaled"] == pytest.approx(
            {name: np.max(np.abs(measures[name][upto])) / np.max(scales[name][upto]) for name in scales}, rel=1e-14)
    run.metadata["duration"] = "1000"
    assert [h["t"] for h in analyze.measure(run).by_horizon] == [10.0, 100.0]


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_what_measure_allocates_does_not_grow_with_the_run(monkeypatch):
    """With 10^4-sample blocks, measuring 2 * 10^6 samples allocates under a tenth of the
    run's own columns (whole-column residuals alone would be a third of them)."""
    run = pendulum_run(2_000_000)
    monkeypatch.setattr(drift, "BLOCK", 10_000)
    columns = run.data.memory_usage(index=False).sum()
    tracemalloc.start()
    try:
        analyze.measure(run)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < columns / 10, (peak, columns)


def test_a_run_without_samples_measures_to_nothing():
    run = pendulum_run(3)
    run.data = run.data.iloc[:0]
    found = analyze.measure(run)
    assert found.residuals["position_residual"] == {"max": None, "final": None, "rms": None, "growth": None}
    assert found.curves == {} and found.check == {} and found.references == {} == found.reference_curves


def test_load_each_reads_a_file_only_when_the_iteration_reaches_it(tmp_path, monkeypatch):
    from simulate import Run, record

    for name in ("a", "b"):
        record(Run(model="pendulum", duration=0.5), tmp_path / f"{name}.mcap")
    each = analyze.load_each([tmp_path])
    read = []
    monkeypatch.setattr(analyze.recordings, "load", lambda path: read.append(Path(path).name) or path)
    assert len(each) == 2 and read == []
    iterator = iter(each)
    next(iterator)
    assert read == ["a.mcap"]


def test_a_non_finite_sample_is_not_measured_away(monkeypatch):
    run = pendulum_run(1000)
    run.data.loc[10, "x"] = np.nan
    run.data.loc[20, "R"] = np.nan
    monkeypatch.setattr(drift, "BLOCK", 100)  # the NaN in the first block, finite blocks after it
    entry = analyze.run_summary(run)
    assert entry["residuals"]["position_residual"]["max"] is None  # NaN, which JSON cannot hold
    assert entry["recorded_residuals_agree"] is False and entry["recorded_disagreement"]["position_residual"] is None
    assert entry["reference_errors"]["tension_error"]["max"] is None


def test_summary_and_report_hold_one_run_at_a_time(tmp_path, monkeypatch):
    """When ``analyze summary`` or ``analyze report`` reads a file, no run read before is alive."""
    import weakref

    from simulate import Run, record

    for v0 in (0.5, 1.0, 1.5):
        record(Run(model="pendulum", parameters={"v0": v0}, duration=0.5), tmp_path / f"v{v0}.mcap")
    runs, alive = [], []
    read = analyze.recordings.load

    def load(path):
        alive.append(sum(ref() is not None for ref in runs))
        run = read(path)
        runs.append(weakref.ref(run))
        return run

    monkeypatch.setattr(analyze.recordings, "load", load)
    assert len(analyze.run_summaries(analyze.load_each([tmp_path]), progress=True)) == 3
    analyze.write_report(analyze.load_each([tmp_path]), tmp_path / "report")
    assert alive == [0] * 6


@pytest.mark.parametrize("seed", range(4))
def test_the_growth_fit_is_scipys_linregress(seed):
    """The power-law fit's line, r^2 and 95% interval against scipy.stats (which the
    analysis no longer imports: it costs an ``analyze`` command seconds)."""
    from scipy import stats

    rng = np.random.default_rng(seed)
    x = np.log(np.geomspace(1.0, 1e3, 40))
    y = rng.uniform(-2, 2) * x + rng.normal(scale=rng.uniform(0.01, 1.0), size=x.size)
    slope, intercept, r2, stderr = drift.least_squares_line(x, y)
    reference = stats.linregress(x, y)
    np.testing.assert_allclose([slope, intercept, r2, stderr],
                               [reference.slope, reference.intercept, reference.rvalue**2, reference.stderr],
                               rtol=1e-12)
    assert drift.stdtrit(x.size - 2, 0.975) == pytest.approx(stats.t.ppf(0.975, x.size - 2), rel=1e-12)
