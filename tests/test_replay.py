"""``analyze replay`` and the live stream: the .rrd is the product, so each test writes one,
has ``rerun rrd verify`` check it, and reads it back with rerun's own reader
(``rerun.chunk.RrdReader``) to count each entity's samples."""

import subprocess
from collections import defaultdict
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rerun.chunk import RrdReader

import analyze
from analyze.cli import main
from analyze.description import describe
from analyze.replay import plotted, run_names, scene_entities, write_rrd
from simulate import Run, record, simulate
from simulate.live import LiveRerun
from simulate.models import MODELS

RUNS = {"pendulum": Run(model="pendulum", duration=2.0, sample_dt=0.01),  # 201 samples
        "vehicle": Run(model="vehicle", duration=12.0, sample_dt=0.02)}  # 601 samples


def contents(path) -> dict[str, dict]:
    """Per entity: temporal rows on ``sim_time``, static rows, and the columns' values."""
    entities = defaultdict(lambda: {"rows": 0, "static": 0, "columns": defaultdict(list)})
    for chunk in RrdReader(path).stream():
        entity = entities[chunk.entity_path]
        if chunk.is_static:
            entity["static"] += chunk.num_rows
        else:
            assert chunk.timeline_names == ["sim_time"], chunk.entity_path
            entity["rows"] += chunk.num_rows
        batch = chunk.to_record_batch()
        for name in batch.schema.names:
            entity["columns"][name].append(batch.column(name))
    return entities


def column(entity: dict, name: str) -> np.ndarray:
    """A component column of single-instance rows as an array, rows first."""
    values = pa.concat_arrays(entity["columns"][name]).to_pylist()
    return np.array([value[0] for value in values], dtype=float)


def verify(rerun_cli, path) -> None:
    result = subprocess.run([rerun_cli, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr


def check_run(entities: dict, model: str, name: str, samples: int) -> None:
    """Every entity the model's geometry describes, with a row per sample (a fixed point: none)."""
    definition = MODELS[model]
    description = describe(definition.description, definition.fields)
    expected = {"pendulum": {"points/pivot", "links/cable", "bodies/mass", "arrows/tension", "trails/mass"},
                "vehicle": {"links/chassis", "links/rear_wheel", "links/front_wheel", "bodies/centre",
                            "arrows/rear_reaction", "arrows/front_reaction", "arrows/drive", "trails/centre"}}[model]
    assert set(scene_entities(description)) == expected
    for path, moves in scene_entities(description).items():
        entity = entities[f"/scene/{name}/{path}"]
        assert entity["static"] >= 1, path  # its style (colour, radius)
        assert entity["rows"] == (samples if moves else 0), path
    for quantity in plotted(description):
        assert entities[f"/plots/{quantity}/{name}"]["rows"] == samples, quantity
    assert entities[f"/metadata/{name}"]["static"] == 1


@pytest.mark.parametrize("model", ["pendulum", "vehicle"])
def test_a_replay_verifies_and_reads_back_every_entity_and_sample(tmp_path, rerun_cli, model):
    record(RUNS[model], tmp_path / "run.mcap")
    recording = analyze.load(tmp_path / "run.mcap")
    samples = write_rrd([recording], tmp_path / "replay.rrd")
    assert samples == len(recording.data) > 100
    verify(rerun_cli, tmp_path / "replay.rrd")
    reader = RrdReader(tmp_path / "replay.rrd")
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    entities = contents(tmp_path / "replay.rrd")
    check_run(entities, model, "acceleration", samples)
    for quantity in plotted(recording.description):  # the series are the recorded columns
        np.testing.assert_allclose(column(entities[f"/plots/{quantity}/acceleration"], "Scalars:scalars"),
                                   recording.data[quantity])
    assert [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []  # written under a temporary name
    if model == "pendulum":  # the mass where the run was (y down, as Rerun draws it)
        positions = np.array([row[0] for row in pa.concat_arrays(
            entities["/scene/acceleration/bodies/mass"]["columns"]["Points2D:positions"]).to_pylist()])
        np.testing.assert_allclose(positions, recording.data[["x", "y"]], rtol=1e-6, atol=1e-6)  # float32
        tension = np.array([row[0] for row in pa.concat_arrays(  # towards the pivot, as long as R is large
            entities["/scene/acceleration/arrows/tension"]["columns"]["Arrows2D:vectors"]).to_pylist()])
        xy = recording.data[["x", "y"]].to_numpy()
        pull = -xy * (recording.data["R"].to_numpy() / np.hypot(xy[:, 0], xy[:, 1]))[:, None]
        ratio = np.linalg.norm(tension, axis=1) / np.linalg.norm(pull, axis=1)
        np.testing.assert_allclose(tension, pull * ratio[0], rtol=1e-4, atol=1e-6)
    else:  # the chassis runs from the rear wheel to the front wheel, a wheelbase apart, the y axis up
        strips = np.array([row[0] for row in pa.concat_arrays(
            entities["/scene/acceleration/links/chassis"]["columns"]["LineStrips2D:strips"]).to_pylist()])
        np.testing.assert_allclose(np.linalg.norm(strips[:, 1] - strips[:, 0], axis=1), recording.parameters["wheelbase"],
                                   rtol=1e-5)
        np.testing.assert_allclose(strips.mean(axis=1), recording.data[["x", "y"]] * [1, -1], rtol=1e-5, atol=1e-5)
        heading = strips[:, 1] - strips[:, 0]  # along (cos theta, sin theta) once y is drawn up
        theta = recording.data["theta"].to_numpy()
        np.testing.assert_allclose(heading / recording.parameters["wheelbase"],
                                   np.column_stack([np.cos(theta), np.sin(theta)]), atol=1e-5)


def test_the_formulations_of_a_model_overlay_in_one_replay(tmp_path, rerun_cli, capsys):
    formulations = ("acceleration", "baumgarte", "projection")
    paths = []
    for formulation in formulations:
        paths.append(tmp_path / f"{formulation}.mcap")
        record(Run(model="pendulum", formulation=formulation, duration=1.0, sample_dt=0.01), paths[-1])
    assert main(["replay", *map(str, paths), "--rrd", str(tmp_path / "overlay.rrd")]) == 0
    assert "3 run(s), 303 samples" in capsys.readouterr().out
    verify(rerun_cli, tmp_path / "overlay.rrd")
    entities = contents(tmp_path / "overlay.rrd")
    for formulation in formulations:
        check_run(entities, "pendulum", formulation, 101)
    # each run its own colour, in its scene and its series alike
    colours = {f: pa.concat_arrays(entities[f"/scene/{f}/bodies/mass"]["columns"]["Points2D:colors"]).to_pylist()[0][0]
               for f in formulations}
    series = {f: pa.concat_arrays(entities[f"/plots/energy/{f}"]["columns"]["SeriesLines:colors"]).to_pylist()[0][0]
              for f in formulations}
    assert colours == series and len(set(colours.values())) == 3


def test_runs_that_share_a_formulation_get_distinct_names(tmp_path):
    for rtol in (1e-3, 1e-6):
        record(Run(model="pendulum", rtol=rtol, duration=0.5), tmp_path / f"r{rtol:g}.mcap")
    samples = write_rrd(analyze.load_all([tmp_path]), tmp_path / "r.rrd")
    scenes = {path.split("/")[2] for path in contents(tmp_path / "r.rrd") if path.startswith("/scene/")}
    assert scenes == {"acceleration_RK45_rtol1e-03", "acceleration_RK45_rtol1e-06"} and samples > 0


def test_bad_input_is_one_line_and_exit_2_and_leaves_the_output_alone(tmp_path, cli, capsys):
    record(RUNS["pendulum"], tmp_path / "ok.mcap")
    (tmp_path / "old.rrd").write_bytes(b"previous")
    (tmp_path / "junk.mcap").write_text("not an MCAP file")
    ok, old = str(tmp_path / "ok.mcap"), str(tmp_path / "old.rrd")
    result = cli("analyze", "replay", "missing.mcap", "--rrd", "old.rrd", cwd=tmp_path)  # as a user runs it
    assert result.returncode == 2 and result.stderr == "analyze: error: missing.mcap: no such file or folder\n"
    for args in ([str(tmp_path / "junk.mcap"), "--rrd", old], [ok, "--rrd", str(tmp_path / "out.txt")],
                 [ok, "--rrd", str(tmp_path / "no" / "folder" / "out.rrd")]):
        assert main(["replay", *args]) == 2, args  # the same entry point, in this process: faster
        error = capsys.readouterr().err
        assert error.startswith("analyze: error: ") and error.count("\n") == 1, error
    assert (tmp_path / "old.rrd").read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["junk.mcap", "ok.mcap", "old.rrd"]


@pytest.mark.parametrize("model", ["pendulum", "vehicle"])
def test_the_live_stream_sends_every_block(tmp_path, rerun_cli, model):
    trajectory = simulate(RUNS[model])
    definition = MODELS[model]
    parameters = {p.name: p.default for p in definition.parameters}
    live = LiveRerun(model, definition.fields, "acceleration RK45", parameters=parameters, spawn=False,
                     rrd_path=tmp_path / "live.rrd", description=definition.description)
    for block in np.array_split(trajectory.rows, 3):  # as the run hands them on
        live.write(block)
    assert not (tmp_path / "live.rrd").exists()  # not before it is complete
    live.close()
    verify(rerun_cli, tmp_path / "live.rrd")
    entities = contents(tmp_path / "live.rrd")
    samples = len(trajectory.rows)
    check_run(entities, model, "acceleration_RK45", samples)
    trail = "trails/mass" if model == "pendulum" else "trails/centre"
    strips = np.array([row[0] for row in pa.concat_arrays(
        entities[f"/scene/acceleration_RK45/{trail}"]["columns"]["LineStrips2D:strips"]).to_pylist()])
    xy = trajectory.rows[:, 1:3] * ([1, 1] if model == "pendulum" else [1, -1])  # the vehicle's y axis points up
    np.testing.assert_allclose(strips[1:, 0], xy[:-1], rtol=1e-5, atol=1e-5)  # each segment from the previous sample,
    np.testing.assert_allclose(strips[:, 1], xy, rtol=1e-5, atol=1e-5)  # across the blocks' seams too


def test_an_interrupted_live_stream_leaves_no_file(tmp_path):
    definition = MODELS["pendulum"]
    with pytest.raises(KeyboardInterrupt):
        with LiveRerun("pendulum", definition.fields, "run", spawn=False, rrd_path=tmp_path / "live.rrd",
                       description=definition.description) as live:
            live.write(simulate(RUNS["pendulum"]).rows[:10])
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_the_replay_benchmark_runs():
    from benchmarks import replay

    rows = replay.run(quick=True, samples=2_000, per_row_samples=200)
    assert [r["unit"] for r in rows] == ["samples/s"]
    assert all(r["driftlab"] > 0 and r["baseline"] > 0 and r["ratio"] > 0 for r in rows)


def test_simulate_rerun_streams_the_run_as_it_is_computed(tmp_path, monkeypatch, rerun_cli):
    """``simulate ... --rerun`` feeds LiveRerun with every block; here it streams to a file
    instead of a spawned viewer (there is no display)."""
    import simulate.live
    from simulate import cli as simulate_cli

    rrd = tmp_path / "live.rrd"
    real = simulate.live.LiveRerun
    monkeypatch.setattr(simulate.live, "LiveRerun",
                        lambda *args, **kwargs: real(*args, **kwargs | {"spawn": False, "rrd_path": rrd}))
    monkeypatch.setattr(simulate_cli, "_check_display", lambda: None)  # no display here: a file instead
    out = tmp_path / "run.mcap"
    assert simulate_cli.main(["pendulum", "--duration", "2", "--rerun", "--out", str(out)]) == 0
    verified = subprocess.run([rerun_cli, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120)
    assert verified.returncode == 0, verified.stderr
    assert rrd.stat().st_size > 0 and out.exists()


def test_a_replay_from_load_each_holds_one_run_at_a_time(tmp_path, monkeypatch):
    """The blueprint and the arrow scale need every run first: the replay reads the files
    twice rather than keep them all (when a file is read, no run read before is alive)."""
    import weakref

    from analyze import recordings

    for v0 in (0.5, 1.0, 1.5, 2.0):
        record(Run(model="pendulum", parameters={"v0": v0}, duration=0.5), tmp_path / f"v{v0}.mcap")
    runs, most = [], []
    read = recordings.load

    def load(path):
        most.append(sum(ref() is not None for ref in runs))
        run = read(path)
        runs.append(weakref.ref(run))
        return run

    monkeypatch.setattr(recordings, "load", load)
    samples = write_rrd(analyze.load_each([tmp_path]), tmp_path / "each.rrd")
    assert len(most) == 8 and max(most) == 0, most  # each file read twice; the run before is gone by then
    reference = write_rrd(analyze.load_all([tmp_path]), tmp_path / "all.rrd")
    assert samples == reference > 0
    assert contents(tmp_path / "each.rrd").keys() == contents(tmp_path / "all.rrd").keys()


@pytest.mark.slow
def test_analyze_replay_streams_a_long_run_from_its_file(tmp_path, rerun_cli, monkeypatch):
    """``analyze replay`` takes a long run's scales and frame from a preview (an even spread of
    its samples) and sends the samples as it reads them from the file, a chunk at a time:
    every sample arrives, equal to the replay of the whole run in memory, and what Python
    holds meanwhile does not grow with the run (measured: about 6 MB, a few chunks' bytes)."""
    import tracemalloc

    from analyze import replay

    monkeypatch.setattr(replay, "PREVIEW_SAMPLES", 5000)
    peaks, columns = {}, {}
    for duration in (10.0, 30.0):  # 100,001 and 300,001 samples
        path = tmp_path / f"long{duration:g}.mcap"
        record(Run(model="pendulum", duration=duration, sample_dt=1e-4), path)
        columns[duration] = analyze.load(path).data.memory_usage(index=False).sum()
        tracemalloc.start()
        try:
            assert main(["replay", str(path), "--rrd", str(path.with_suffix(".rrd"))]) == 0
            peaks[duration] = tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()
    assert peaks[30.0] < 1.5 * peaks[10.0] and peaks[30.0] < columns[30.0] / 3, (peaks, columns)
    streamed = tmp_path / "long10.rrd"
    verify(rerun_cli, streamed)
    write_rrd([analyze.load(tmp_path / "long10.mcap")], tmp_path / "whole.rrd")
    streamed, reference = contents(streamed), contents(tmp_path / "whole.rrd")
    assert {e: v["rows"] for e, v in streamed.items()} == {e: v["rows"] for e, v in reference.items()}
    assert streamed["/plots/position_residual/acceleration"]["rows"] == 100_001
    for entity in (e for e in reference if e.startswith("/plots/")):
        np.testing.assert_array_equal(column(streamed[entity], "Scalars:scalars"),
                                      column(reference[entity], "Scalars:scalars"))


def test_spawn_streams_the_replay_the_rrd_holds_to_the_viewer(tmp_path, rerun_cli, monkeypatch):
    """--spawn (with a display) spawns rerun-sdk's viewer and streams it what the .rrd holds;
    here the spawned viewer is replaced by a file, at that one call."""
    import rerun as rr

    record(RUNS["pendulum"], tmp_path / "run.mcap")
    seen = {}

    def spawn(*, recording, executable_path=None, **options):
        seen["stream"], seen["viewer"] = recording, executable_path
        recording.save(tmp_path / "viewer.rrd")

    monkeypatch.setattr(rr, "spawn", spawn)
    monkeypatch.setenv("DISPLAY", ":0")
    assert main(["replay", str(tmp_path / "run.mcap"), "--rrd", str(tmp_path / "replay.rrd"), "--spawn"]) == 0
    seen["stream"].disconnect()
    assert seen["viewer"] is None or seen["viewer"].endswith("rerun")
    verify(rerun_cli, tmp_path / "viewer.rrd")
    streamed, written = contents(tmp_path / "viewer.rrd"), contents(tmp_path / "replay.rrd")
    assert {path: (e["rows"], e["static"]) for path, e in streamed.items()} == \
        {path: (e["rows"], e["static"]) for path, e in written.items()}
    check_run(streamed, "pendulum", "acceleration", 201)


EXAMPLE = Path(__file__).resolve().parents[1] / "examples/spherical_pendulum.py"


def views(path) -> dict[str, str]:
    """The replay blueprint's views: display name -> kind ("2D", "3D", "TimeSeries", ...)."""
    reader = RrdReader(path)
    (store,) = reader.blueprints()
    found = {}
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:class_identifier" in batch.schema.names:
            for name, kind in zip(batch.column("ViewBlueprint:display_name").to_pylist(),
                                  batch.column("ViewBlueprint:class_identifier").to_pylist()):
                found[name[0]] = kind[0]
    return found


def rows_of(entity: dict, name: str) -> np.ndarray:
    """A component column of single-instance rows (points, strips, vectors) as an array."""
    return np.array([row[0] for row in pa.concat_arrays(entity["columns"][name]).to_pylist()], dtype=float)


def test_a_spatial_model_replays_in_3d_beside_a_planar_one_in_2d(tmp_path, rerun_cli):
    """The spherical pendulum (points of three formulas) in Rerun's 3D archetypes and a 3D view,
    where its recorded states put it; the planar pendulum in the same replay stays 2D."""
    record(Run(model=str(EXAMPLE), duration=2.0, sample_dt=0.01), tmp_path / "sphere.mcap")
    record(RUNS["pendulum"], tmp_path / "pendulum.mcap")
    runs = [analyze.load(tmp_path / "sphere.mcap"), analyze.load(tmp_path / "pendulum.mcap")]
    samples = write_rrd(runs, tmp_path / "replay.rrd")
    verify(rerun_cli, tmp_path / "replay.rrd")
    sphere, pendulum = run_names(runs)
    entities = contents(tmp_path / "replay.rrd")
    assert samples == len(runs[0].data) + len(runs[1].data)
    shown = views(tmp_path / "replay.rrd")
    assert (shown["spherical-pendulum scene"], shown["pendulum scene"]) == ("3D", "2D")
    ours = {path: e for path, e in entities.items() if path.startswith(f"/scene/{sphere}/")}
    theirs = {path: e for path, e in entities.items() if path.startswith(f"/scene/{pendulum}/")}
    assert set(ours) == {f"/scene/{sphere}/{p}" for p in ("points/pivot", "links/rod", "bodies/bob", "arrows/tension",
                                                          "trails/bob")}
    archetypes = lambda group: {c.split(":")[0] for e in group.values() for c in e["columns"] if ":" in c}  # noqa: E731
    assert archetypes(ours) == {"Points3D", "LineStrips3D", "Arrows3D"}
    assert archetypes(theirs) == {"Points2D", "LineStrips2D", "Arrows2D"}
    data = runs[0].data
    bob = data[["x", "y", "z"]].to_numpy()
    assert np.ptp(bob[:, 1]) > 0.3 and np.ptp(bob[:, 2]) > 0.3  # it swings out of every plane
    np.testing.assert_allclose(rows_of(ours[f"/scene/{sphere}/bodies/bob"], "Points3D:positions"), bob,
                               rtol=1e-6, atol=1e-6)  # float32
    strips = rows_of(ours[f"/scene/{sphere}/links/rod"], "LineStrips3D:strips")
    np.testing.assert_allclose(strips[:, 0], 0, atol=1e-7)
    np.testing.assert_allclose(strips[:, 1], bob, rtol=1e-6, atol=1e-6)
    pivot = [row for row in pa.concat_arrays(ours[f"/scene/{sphere}/points/pivot"]["columns"]["Points3D:positions"])
             .to_pylist() if row]
    assert pivot == [[[0.0, 0.0, 0.0]]]
    vectors = rows_of(ours[f"/scene/{sphere}/arrows/tension"], "Arrows3D:vectors")
    pull = -bob * data["tension"].to_numpy()[:, None]  # the rod's pull on the bob, tension * (-r / l), l = 1
    ratio = np.linalg.norm(vectors, axis=1) / np.linalg.norm(pull, axis=1)
    np.testing.assert_allclose(vectors, pull * ratio[0], rtol=1e-4, atol=1e-6)
    trail = rows_of(ours[f"/scene/{sphere}/trails/bob"], "LineStrips3D:strips")
    np.testing.assert_allclose(trail[:, 1], bob, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(trail[1:, 0], bob[:-1], rtol=1e-6, atol=1e-6)  # each segment from the sample before
