"""``--scene``: a ``/<model>/scene`` channel of ``foxglove.SceneUpdate`` messages beside the
state topic, read back by third parties (the plain ``mcap`` reader, protobuf classes built
from the file's own schema, ``rerun mcap check``) and checked against the recorded states by
formulas written here from the mechanisms, not by the description the writer drew from."""

import math
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
import zstandard
from mcap.reader import make_reader
from mcap.records import Chunk, MessageIndex
from mcap.stream_reader import StreamReader
from plain_mcap import decode_topic, read_with_plain_mcap

import analyze
from analyze.expressions import parse
from simulate import Run, record
from simulate.errors import UsageError
from simulate.models import MODELS
from simulate.scene import MAX_MESSAGES, RATE, TRAIL_POINTS, Decimator, SceneGeometry

EXAMPLE = Path(__file__).resolve().parents[1] / "examples/spherical_pendulum.py"
# sample_dt is no divisor of 1/30 s: no sample falls on a slot boundary, so which sample
# starts each slot is unambiguous
RUNS = {
    "pendulum": Run(model="pendulum", parameters={"v0": 2.0}, duration=3.0, sample_dt=0.0061, rtol=1e-8, atol=1e-10),
    "vehicle": Run(model="vehicle", duration=20.0, sample_dt=0.0061),
}


def _record(run, path):
    assert record(run, path, scene=True).status == "ok"
    return path


def _states(path, model):
    """The state topic's field names, rows and log times, as the plain reader decodes them."""
    _, messages = decode_topic(path, f"/{model}/state")
    names = [f.name for f in messages[0][1].DESCRIPTOR.fields]
    rows = np.array([[getattr(m, n) for n in names] for _, m in messages])
    return names, rows, np.array([t for t, _ in messages])


def _scene(path, model):
    """(log_time, {entity id: entity}) per scene message."""
    summary, messages = decode_topic(path, f"/{model}/scene")
    (schema,) = [summary.schemas[c.schema_id] for c in summary.channels.values() if c.topic == f"/{model}/scene"]
    assert schema.name == "foxglove.SceneUpdate" and schema.encoding == "protobuf"
    return [(t, {e.id: e for e in message.entities}) for t, message in messages]


def _xy(point):
    return np.array([point.x, point.y])


def _arrow(entity):
    """(position, unit direction or None for a zero arrow, length) of an entity's one arrow."""
    (arrow,) = entity.arrows
    pose = arrow.pose
    angle = 2 * math.atan2(pose.orientation.z, pose.orientation.w)
    length = arrow.shaft_length + arrow.head_length
    return _xy(pose.position), (np.array([math.cos(angle), math.sin(angle)]) if length > 0 else None), length


def _row_at(names, rows, log_times):
    index = {int(t): i for i, t in enumerate(log_times)}
    return lambda t: dict(zip(names, rows[index[int(t)]]))


def _expected_scene_times(t):
    """The first sample of each 1/RATE s slot, and the last sample."""
    slots = np.floor(t * RATE)
    keep = np.concatenate(([True], slots[1:] > slots[:-1]))
    keep[-1] = True
    return t[keep]


@pytest.mark.parametrize("model", RUNS)
def test_scene_messages_are_decimated_to_the_first_sample_of_each_slot(model, tmp_path):
    path = _record(RUNS[model], tmp_path / "run.mcap")
    names, rows, log_times = _states(path, model)
    scene_times = np.array([t for t, _ in _scene(path, model)])
    expected = _expected_scene_times(rows[:, names.index("t")])
    np.testing.assert_array_equal(scene_times, np.rint(expected * 1e9).astype(np.int64))
    assert len(scene_times) <= RATE * RUNS[model].duration + 2 < len(log_times)


def test_pendulum_scene_draws_the_recorded_states(tmp_path):
    path = _record(RUNS["pendulum"], tmp_path / "run.mcap")
    names, rows, log_times = _states(path, "pendulum")
    state = _row_at(names, rows, log_times)
    scene = _scene(path, "pendulum")
    tensions = np.array([state(t)["R"] for t, _ in scene])
    scale = 0.5 * 1.0 / np.percentile(np.abs(tensions), 95)  # half the cable length for a typical tension
    masses = []
    for t, entities in scene:
        s = state(t)
        mass = np.array([s["x"], -s["y"]])  # y points down in the model, up in the 3D panel
        (sphere,) = entities["bodies/mass"].spheres
        np.testing.assert_allclose(_xy(sphere.pose.position), mass, rtol=0, atol=1e-12)
        (pivot,) = entities["fixed/pivot"].spheres
        np.testing.assert_allclose(_xy(pivot.pose.position), [0, 0], atol=1e-15)
        (cable,) = entities["links/cable"].lines
        np.testing.assert_allclose([_xy(p) for p in cable.points], [[0, 0], mass], rtol=0, atol=1e-12)
        at, direction, length = _arrow(entities["arrows/tension"])
        np.testing.assert_allclose(at, mass, rtol=0, atol=1e-12)
        np.testing.assert_allclose(length, abs(s["R"]) * scale, rtol=1e-9)
        if s["R"] != 0:  # a positive tension pulls the mass towards the pivot
            np.testing.assert_allclose(direction, -np.sign(s["R"]) * mass / np.hypot(*mass), atol=1e-9)
        masses.append(mass)
        (trail,) = entities["trails/mass"].lines
        path_drawn = np.array([_xy(p) for p in trail.points])
        np.testing.assert_allclose(path_drawn[-1], mass, rtol=0, atol=1e-12)  # the trail ends at the mass
        assert len(path_drawn) <= TRAIL_POINTS + 1
        assert all(np.any(np.all(np.abs(np.array(masses) - p) < 1e-12, axis=1)) for p in path_drawn)
    assert len(scene) > 80 and np.ptp(tensions) > 1.0  # it swings: the tension changes


def test_vehicle_scene_draws_the_recorded_states(tmp_path):
    path = _record(RUNS["vehicle"], tmp_path / "run.mcap")
    names, rows, log_times = _states(path, "vehicle")
    state = _row_at(names, rows, log_times)
    scene = _scene(path, "vehicle")
    forces = np.concatenate([[abs(state(t)[f]) for t, _ in scene] for f in ("R_R", "R_F", "P")])
    scale = 0.5 * 1.0 / np.percentile(forces, 95)  # half the wheelbase for a typical force
    half, wheel = 0.5, 0.35  # of the wheelbase (1 m)
    for t, entities in scene:
        s = state(t)
        centre = np.array([s["x"], s["y"]])  # y up: drawn as recorded
        heading = np.array([math.cos(s["theta"]), -math.sin(s["theta"])])  # the source's chassis direction
        steered = np.array([math.cos(s["theta"] + s["alpha"]), -math.sin(s["theta"] + s["alpha"])])
        rear, front = centre - half * heading, centre + half * heading
        (body,) = entities["bodies/centre"].spheres
        np.testing.assert_allclose(_xy(body.pose.position), centre, atol=1e-12)
        (chassis,) = entities["links/chassis"].lines
        np.testing.assert_allclose([_xy(p) for p in chassis.points], [rear, front], atol=1e-12)
        for wheel_name, axle, direction in (("rear_wheel", rear, heading), ("front_wheel", front, steered)):
            (line,) = entities[f"links/{wheel_name}"].lines
            np.testing.assert_allclose([_xy(p) for p in line.points],
                                       [axle - wheel / 2 * direction, axle + wheel / 2 * direction], atol=1e-12)
        # a wheel's reaction is along its axle, perpendicular to the wheel; the drive pushes along the chassis
        for arrow, at, force, along in (("rear_reaction", rear, s["R_R"], heading),
                                        ("front_reaction", front, s["R_F"], steered),
                                        ("drive", rear, s["P"], None)):
            drawn_at, direction, length = _arrow(entities[f"arrows/{arrow}"])
            np.testing.assert_allclose(drawn_at, at, atol=1e-12)
            np.testing.assert_allclose(length, abs(force) * scale, rtol=1e-9, atol=1e-15)
            if abs(force) > 1e-12:
                expected = heading if along is None else np.array([-along[1], along[0]])
                np.testing.assert_allclose(direction, np.sign(force) * expected, atol=1e-9)
        (trail,) = entities["trails/centre"].lines
        np.testing.assert_allclose(_xy(trail.points[-1]), centre, atol=1e-12)
    assert len(scene) > 500


@pytest.mark.parametrize("model", sorted(MODELS))
def test_every_model_draws_its_described_geometry(model, tmp_path):
    """Any model (the new ones too): every described link, body, arrow and trail is an entity
    of every message; bodies and link ends sit where the description's formulas put them."""
    description = MODELS[model].description
    geometry = description["geometry"]
    run = Run(model=model, duration=min(2.0, MODELS[model].default_duration), sample_dt=0.01)
    path = _record(run, tmp_path / "run.mcap")
    names, rows, log_times = _states(path, model)
    state = _row_at(names, rows, log_times)
    with open(path, "rb") as stream:  # the run's parameters, as the plain reader finds them
        run_record = {m.name: dict(m.metadata) for m in make_reader(stream).iter_metadata()}["run"]
    parameters = {key.split(".", 1)[1]: float(value) for key, value in run_record.items() if key.startswith("parameter.")}
    flip = -1.0 if geometry.get("y_down") else 1.0

    spatial = len(next(iter(geometry["points"].values()))) == 3  # (x, y, z), z up: drawn as it is
    position = _xyz if spatial else _xy

    def where(point, s):
        values = [parse(text).evaluate({**parameters, **s}) for text in geometry["points"][point]]
        return np.array(values if spatial else [values[0], flip * values[1]])

    scene = _scene(path, model)
    assert len(scene) >= RATE * run.duration
    for t, entities in scene:
        s = state(t)
        assert {f"links/{link['name']}" for link in geometry.get("links", [])} <= entities.keys()
        assert {f"arrows/{arrow['name']}" for arrow in geometry.get("arrows", [])} <= entities.keys()
        for body in geometry.get("bodies", []):
            (sphere,) = entities[f"bodies/{body}"].spheres
            np.testing.assert_allclose(position(sphere.pose.position), where(body, s), rtol=1e-12, atol=1e-12)
        for link in geometry.get("links", []):
            (line,) = entities[f"links/{link['name']}"].lines
            np.testing.assert_allclose([position(p) for p in line.points], [where(link["from"], s), where(link["to"], s)],
                                       rtol=1e-12, atol=1e-12)
        for trail in geometry.get("trails", []):
            (line,) = entities[f"trails/{trail}"].lines
            np.testing.assert_allclose(position(line.points[-1]), where(trail, s), rtol=1e-12, atol=1e-12)
        for entity in entities.values():
            assert entity.timestamp.ToNanoseconds() == t and entity.frame_id == "world", entity.id
            values = [v for a in entity.arrows for v in (a.shaft_length, a.head_length, a.pose.position.x)]
            values += [c for line in entity.lines for p in line.points for c in (p.x, p.y)]
            assert np.all(np.isfinite(values)), entity.id


@pytest.mark.parametrize("model", RUNS)
def test_the_file_stays_valid_and_analyze_reads_its_state_topic(model, tmp_path):
    run = RUNS[model]
    with_scene, without = _record(run, tmp_path / "scene.mcap"), tmp_path / "plain.mcap"
    record(run, without)
    # the state topic is unchanged by the scene beside it: analyze reads the same samples
    assert analyze.load(with_scene).data.equals(analyze.load(without).data)
    _, _, _, plain_rows, _, _ = read_with_plain_mcap(without)
    _, rows, _ = _states(with_scene, model)
    assert rows.tobytes() == plain_rows.tobytes()
    with open(with_scene, "rb") as stream:  # the plain reader, checking every CRC
        reader = make_reader(stream, validate_crcs=True)
        summary = reader.get_summary()
        topics = {c.id: c.topic for c in summary.channels.values()}
        counts = {}
        for _, channel, _ in reader.iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
    assert set(counts) == {f"/{model}/state", f"/{model}/scene"}
    assert {topics[i]: n for i, n in summary.statistics.channel_message_counts.items()} == counts
    assert summary.statistics.message_count == sum(counts.values())
    assert summary.statistics.channel_count == 2 and summary.statistics.schema_count == 2
    _check_message_indexes(with_scene, topics)


def _check_message_indexes(path, topics):
    """Every message index entry points at a message record of its channel, at its log time,
    and indexes every message of each chunk."""
    chunk, indexed = None, {}
    records = list(StreamReader(str(path), emit_chunks=True, validate_crcs=True).records)
    for item in records + [None]:
        if (item is None or isinstance(item, Chunk)) and chunk is not None:
            data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
            messages = 0
            for channel_id, entries in indexed.items():
                for log_time, offset in entries:
                    opcode, _, channel, _, logged = struct.unpack_from("<BQHIQ", data, offset)
                    assert (opcode, channel, logged) == (0x05, channel_id, log_time)
                    messages += 1
            assert messages == _count_records(data) and chunk.message_start_time == min(
                t for entries in indexed.values() for t, _ in entries)
        if isinstance(item, Chunk):
            chunk, indexed = item, {}
        elif isinstance(item, MessageIndex):
            assert item.channel_id in topics
            indexed[item.channel_id] = item.records
    assert chunk is not None


def _count_records(data: bytes) -> int:
    position, count = 0, 0
    while position < len(data):
        opcode, length = struct.unpack_from("<BQ", data, position)
        count += opcode == 0x05
        position += 9 + length
    return count


@pytest.mark.parametrize("model", RUNS)
def test_rerun_mcap_check_reports_no_issue_on_either_channel(model, tmp_path, rerun_cli):
    path = _record(RUNS[model], tmp_path / "run.mcap")
    result = subprocess.run([rerun_cli, "mcap", "check", "--full", str(path)], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    for topic in (f"/{model}/state", f"/{model}/scene"):
        (line,) = [line for line in result.stdout.splitlines() if topic in line.split()]
        assert line.split()[0] == "ok" and line.split()[-1] == "—", result.stdout


def test_a_long_run_writes_a_bounded_number_of_scene_messages():
    """10^6 samples over 10^5 s: the scene keeps at most MAX_MESSAGES (+ the last sample)."""
    duration, n = 1e5, 10**6
    decimator = Decimator(duration)
    t = np.linspace(0.0, duration, n)
    for block in np.array_split(np.column_stack([t, np.sin(t)]), 300):
        decimator.take(block)
    kept = decimator.rows()
    assert len(kept) <= MAX_MESSAGES + 1 and kept[-1, 0] == duration and kept[0, 0] == 0.0
    assert np.all(np.diff(np.floor(kept[:-1, 0] / (duration / MAX_MESSAGES))) > 0)


def test_a_run_of_unknown_length_is_decimated_as_its_final_interval_would_be():
    """A loop recorded through simulate.open_recording does not say how long it will run: the
    interval doubles as samples come, and what is kept is exactly the first sample of each
    slot of the final interval (and the last sample), at most MAX_MESSAGES of them."""
    duration, n = 1e4, 10**6
    decimator = Decimator(None)
    t = np.linspace(0.0, duration, n)
    for block in np.array_split(np.column_stack([t, np.sin(t)]), 300):
        decimator.take(block)
    kept = decimator.rows()
    assert decimator.interval == 2 ** round(math.log2(decimator.interval * RATE)) / RATE > duration / MAX_MESSAGES
    slots = np.floor(t / decimator.interval)
    first = np.concatenate(([True], slots[1:] > slots[:-1]))
    first[-1] = True
    np.testing.assert_array_equal(kept[:, 0], t[first])
    assert len(kept) <= MAX_MESSAGES + 1


def test_a_model_without_geometry_is_refused_in_one_line():
    model = MODELS["pendulum"]
    with pytest.raises(UsageError, match="pendulum does not have"):
        SceneGeometry({"name": "pendulum"}, model.fields, {})
    broken = dict(model.description, geometry=dict(model.description["geometry"], size="__import__('os')"))
    with pytest.raises(UsageError, match="cannot be drawn"):
        SceneGeometry(broken, model.fields, {"length": 1.0})
    dangling = dict(model.description, geometry=dict(model.description["geometry"], trails=["bob"]))
    with pytest.raises(UsageError, match="no point 'bob'"):
        SceneGeometry(dangling, model.fields, {"length": 1.0})


def test_the_scene_option_on_the_command_line(cli, tmp_path):
    out = tmp_path / "swing.mcap"
    result = cli("simulate", "pendulum", "--duration", "1", "--sample-dt", "0.01", "--scene", "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert RATE <= len(_scene(out, "pendulum")) <= RATE + 2  # 101 samples, one per 1/30 s slot and the last
    assert len(analyze.load(out).data) == 101


def _xyz(point):
    return np.array([point.x, point.y, point.z])


def _x_axis(orientation):
    """Where a pose's orientation (a unit quaternion) turns the x axis: its rotation matrix's
    first column."""
    w, x, y, z = orientation.w, orientation.x, orientation.y, orientation.z
    return np.array([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)])


def test_the_spherical_pendulum_scene_is_drawn_in_3d(tmp_path):
    """examples/spherical_pendulum.py, declared with points (x, y, z): the bob, the rod, the
    rod's pull and the trail where the recorded state puts them, z included."""
    run = Run(model=str(EXAMPLE), duration=2.0, sample_dt=0.0061, rtol=1e-8, atol=1e-10)
    path = _record(run, tmp_path / "sphere.mcap")
    names, rows, log_times = _states(path, "spherical-pendulum")
    state = _row_at(names, rows, log_times)
    scene = _scene(path, "spherical-pendulum")
    # the rod's pull on the bob is tension * (-r / l), l = 1: half the rod long for a typical pull
    pulls = [state(t)["tension"] * np.linalg.norm([state(t)[c] for c in "xyz"]) for t, _ in scene]
    scale = 0.5 * 1.0 / np.percentile(np.abs(pulls), 95)
    bobs = []
    for t, entities in scene:
        s = state(t)
        bob = np.array([s["x"], s["y"], s["z"]])
        (sphere,) = entities["bodies/bob"].spheres
        np.testing.assert_allclose(_xyz(sphere.pose.position), bob, rtol=0, atol=1e-12)
        (pivot,) = entities["fixed/pivot"].spheres
        np.testing.assert_allclose(_xyz(pivot.pose.position), [0, 0, 0], atol=1e-15)
        (rod,) = entities["links/rod"].lines
        np.testing.assert_allclose([_xyz(p) for p in rod.points], [[0, 0, 0], bob], rtol=0, atol=1e-12)
        (arrow,) = entities["arrows/tension"].arrows
        np.testing.assert_allclose(_xyz(arrow.pose.position), bob, rtol=0, atol=1e-12)
        np.testing.assert_allclose(arrow.shaft_length + arrow.head_length,
                                   abs(s["tension"]) * np.linalg.norm(bob) * scale, rtol=1e-9)
        if s["tension"] != 0:  # a positive tension pulls the bob towards the pivot, in space
            np.testing.assert_allclose(_x_axis(arrow.pose.orientation),
                                       -np.sign(s["tension"]) * bob / np.linalg.norm(bob), atol=1e-9)
        (trail,) = entities["trails/bob"].lines
        np.testing.assert_allclose(_xyz(trail.points[-1]), bob, rtol=0, atol=1e-12)
        bobs.append(bob)
    bobs = np.array(bobs)
    assert len(scene) > 50 and np.ptp(bobs[:, 1]) > 0.3 and np.ptp(bobs[:, 2]) > 0.3  # it swings out of every plane
