"""Reliability, second round: writers that meet on one path, sweeps that are stopped,
resumed, or lose their Dask scheduler, and a scheduler that never answers."""

import fcntl
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
from conftest import SCHEDULER_TIMEOUT

import analyze
from simulate import Run, record, sweep
from test_reliability import start_long_run

PYTHON = sys.executable
QUICK = "[sweep]\nmodels = ['pendulum']\nrtol = [1e-4, 1e-6]\nduration = 1\n"


def sweep_cli(config_path: Path, out: Path, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([PYTHON, "-m", "simulate.cli", "sweep", str(config_path), "--out", str(out), *args],
                          capture_output=True, text=True, timeout=timeout)


def start_sweep(config_path: Path, out: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen([PYTHON, "-m", "simulate.cli", "sweep", str(config_path), "--out", str(out), *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def write_config(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def index_entries(out: Path) -> dict[str, dict]:
    return {entry["file"]: entry for entry in json.loads((out / sweep.INDEX).read_text())["points"]}


def hidden_files(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def pid_of_no_process() -> int:
    """A PID that no visible process has, as a writer's PID looks from another PID namespace."""
    for pid in range(int(Path("/proc/sys/kernel/pid_max").read_text()) - 1, 1, -1):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return pid
        except PermissionError:
            continue
    raise AssertionError("every PID is taken")


def wait_until(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


# -- item 1: a second writer of one path, and the lock that tells live from stale -------------------


def _unshare_works() -> bool:
    if os.geteuid() != 0 or not shutil.which("unshare"):
        return False
    return subprocess.run(["unshare", "--pid", "--fork", "--mount-proc", "true"], capture_output=True,
                          timeout=30).returncode == 0


@pytest.mark.skipif(not _unshare_works(), reason="needs root and unshare (a second PID namespace)")
def test_a_writer_in_another_pid_namespace_leaves_a_live_run_alone(tmp_path):
    """Writer B runs where writer A's PID does not exist (as containers sharing a volume
    do): B's clean-up must not take A's temporary for a dead writer's."""
    out = tmp_path / "shared.mcap"
    writer_a = start_long_run(out)
    try:  # A has created its temporary (on a loaded machine its first bytes may take long to come)
        wait_until(lambda: list(tmp_path.glob(".shared.mcap.*.tmp")), 120, "writer A to start")
        temporary_a = next(tmp_path.glob(".shared.mcap.*.tmp"))
        writer_b = subprocess.run(["unshare", "--pid", "--fork", "--mount-proc", PYTHON, "-m", "simulate.cli",
                                   "pendulum", "--duration", "1", "--out", str(out)],
                                  capture_output=True, text=True, timeout=120)
        assert writer_b.returncode == 0, writer_b.stderr
        assert temporary_a.exists()
        assert analyze.load(out).data["t"].iloc[-1] == 1.0  # B's run is in place meanwhile
        writer_a.send_signal(signal.SIGTERM)
        _, stderr = writer_a.communicate(timeout=60)
    finally:
        writer_a.kill()
    assert writer_a.returncode == 130 and "Traceback" not in stderr, stderr
    # A's run, completed with its samples so far beside B's finished one (which it does not replace)
    assert analyze.load(tmp_path / "shared.interrupted.mcap").status == "interrupted"
    assert analyze.load(out).data["t"].iloc[-1] == 1.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["shared.interrupted.mcap", "shared.mcap"]


def test_a_temporary_is_live_while_its_writer_holds_its_lock_whatever_its_pid(tmp_path):
    out = tmp_path / "shared.mcap"
    invisible = tmp_path / f".shared.mcap.{pid_of_no_process()}.tmp"  # its writer, in another PID namespace
    with open(invisible, "wb") as writer:
        fcntl.flock(writer, fcntl.LOCK_EX)
        writer.write(b"a live writer's first bytes")
        writer.flush()
        record(Run(model="pendulum", duration=1.0), out)
        assert invisible.read_bytes() == b"a live writer's first bytes"
    # its writer is gone (the lock went with it); and PID 1 runs, but holds no lock on this one
    reused = tmp_path / ".shared.mcap.1.tmp"
    reused.write_bytes(b"left by a killed writer whose PID was then reused")
    record(Run(model="pendulum", duration=1.0), out, overwrite=True)
    assert [p.name for p in tmp_path.iterdir()] == ["shared.mcap"]


# -- item 9: what a killed replay left behind ---------------------------------------------------------


def test_the_next_replay_removes_what_a_killed_replay_left(tmp_path, cli):
    run = tmp_path / "run.mcap"
    record(Run(model="pendulum", duration=0.5), run)
    abandoned = [tmp_path / f".replay.rrd.{pid}.tmp" for pid in (pid_of_no_process(), 1)]
    for path in abandoned:
        path.write_bytes(b"\0" * 4096)
    live = tmp_path / f".replay.rrd.{pid_of_no_process()}-0.tmp"
    with open(live, "wb") as writer:  # another replay to the same path, still writing
        fcntl.flock(writer, fcntl.LOCK_EX)
        result = cli("analyze", "replay", str(run), "--rrd", str(tmp_path / "replay.rrd"))
        assert result.returncode == 0, result.stderr
        assert live.exists()
    assert not any(path.exists() for path in abandoned)
    assert (tmp_path / "replay.rrd").stat().st_size > 0


# -- item 22: two writers of one index at once ---------------------------------------------------------


def test_two_processes_rewriting_one_index_never_collide(tmp_path):
    target = tmp_path / sweep.INDEX
    loop = ("import sys; from pathlib import Path; from analyze.locked_files import write_atomically\n"
            "for _ in range(300): write_atomically(Path(sys.argv[1]), sys.argv[2].encode() * 5000)\n")
    writers = [subprocess.Popen([PYTHON, "-c", loop, str(target), tag], stderr=subprocess.PIPE, text=True)
               for tag in ("a", "b")]
    errors = [writer.communicate(timeout=120)[1] for writer in writers]
    assert [writer.returncode for writer in writers] == [0, 0], errors
    assert target.read_bytes() in (b"a" * 5000, b"b" * 5000)
    assert [p.name for p in tmp_path.iterdir()] == [sweep.INDEX]


def test_a_sweep_removes_index_temporaries_nobody_holds(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    abandoned = out / f".{sweep.INDEX}.1.tmp"
    abandoned.write_text("{")
    result = sweep_cli(write_config(tmp_path, QUICK), out, "--workers", "1")
    assert result.returncode == 0, result.stderr
    assert hidden_files(out) == []


def test_a_sweep_removes_the_recordings_temporaries_nobody_holds_and_leaves_a_live_writers(tmp_path):
    # a killed writer's temporaries of a point's recording are removed when the sweep starts;
    # one whose writer still holds it locked (another process writing that file) is left alone
    import fcntl

    out = tmp_path / "out"
    out.mkdir()
    name = sweep.load(write_config(tmp_path, QUICK))[0].file
    abandoned, held = out / f".{name}.1-00000000.tmp", out / f".{name}.2-00000000.tmp"
    abandoned.write_bytes(b"half a recording")
    held.write_bytes(b"being written")
    with open(held, "rb") as writer:
        fcntl.flock(writer, fcntl.LOCK_EX)
        result = sweep_cli(write_config(tmp_path, QUICK), out, "--workers", "1")
        assert result.returncode == 0, result.stderr
        assert hidden_files(out) == [held.name]


# -- item 13: an output folder the sweep cannot write ------------------------------------------------


@pytest.fixture
def unwritable_folder(tmp_path):
    folder = tmp_path / "locked"
    folder.mkdir()
    if os.geteuid() == 0:  # root writes through any mode bits; the immutable attribute stops root too
        if subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode != 0:
            pytest.skip("cannot make a folder unwritable for root here (chattr +i)")
        yield folder
        subprocess.run(["chattr", "-i", str(folder)], check=True)
    else:
        folder.chmod(0o555)
        yield folder
        folder.chmod(0o755)


@pytest.mark.parametrize("where", ["the-folder", "inside-it"])
def test_a_sweep_into_an_unwritable_folder_is_refused_in_one_line(tmp_path, unwritable_folder, where):
    out = unwritable_folder if where == "the-folder" else unwritable_folder / "sweep"
    result = sweep_cli(write_config(tmp_path, QUICK), out, "--workers", "1")
    assert result.returncode == 2, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr, result.stderr
    assert result.stderr.startswith("simulate: error: ") and str(unwritable_folder) in result.stderr
    assert list(unwritable_folder.iterdir()) == []


# -- item 7: a scheduler that accepts connections and never answers -----------------------------------


@pytest.fixture
def silent_listener():
    """A TCP listener on loopback that accepts every connection and never sends a byte;
    yields its address and the list of connections it has accepted."""
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(16)
    accepted = []

    def accept_forever():
        while True:
            try:
                accepted.append(server.accept()[0])
            except OSError:  # closed: the test is over
                return

    threading.Thread(target=accept_forever, daemon=True).start()
    yield f"tcp://127.0.0.1:{server.getsockname()[1]}", accepted
    server.close()
    for connection in accepted:
        connection.close()


def test_a_scheduler_that_never_answers_is_given_up_on_within_the_timeout(tmp_path, silent_listener):
    address, accepted = silent_listener
    out = tmp_path / "out"
    config = write_config(tmp_path, QUICK)
    # the scheduler timeout at 1 s (default 10 s): the same give-up, sooner
    result = subprocess.run([PYTHON, "-c", SCHEDULER_TIMEOUT, "1", "sweep", str(config), "--out", str(out),
                             "--scheduler", address], capture_output=True, text=True, timeout=60)
    assert accepted  # the sweep did get through to the listener
    assert result.returncode == 2, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr, result.stderr
    assert f"cannot reach the Dask scheduler {address!r}: no answer within 1 s" in result.stderr, result.stderr
    assert not out.exists()


def test_sigterm_while_waiting_for_the_scheduler_names_no_index_that_is_not_there(tmp_path, silent_listener):
    address, accepted = silent_listener
    out = tmp_path / "out"
    sweeping = start_sweep(write_config(tmp_path, QUICK), out, "--scheduler", address)
    try:
        wait_until(lambda: accepted, 60, "the sweep to connect")
        sweeping.send_signal(signal.SIGTERM)
        _, stderr = sweeping.communicate(timeout=30)
    finally:
        sweeping.kill()
    assert sweeping.returncode == 130 and "Traceback" not in stderr, stderr
    assert len(stderr.strip().splitlines()) == 1 and "interrupted" in stderr, stderr
    assert sweep.INDEX not in stderr and "nothing written" in stderr
    assert not out.exists()


# -- item 8: a stopped sweep keeps what finished, and a rerun resumes it -------------------------------

# two points of a second each, and one that would run for hours: it is in flight when the signal comes
STOPPED = "[sweep]\nmodels = ['pendulum']\nrtol = 1e-10\natol = 1e-13\nduration = [1, 2, 100000]\n"
LONG_POINT = "pendulum_acceleration_RK45_rtol1e-10_duration=100000.mcap"


def descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (children, theirs, ...), from /proc."""
    children: dict[int, list[int]] = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # ended meanwhile
        children.setdefault(int(fields[1]), []).append(int(stat.parent.name))
    found, todo = set(), [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            found.add(child)
            todo.append(child)
    return found


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_stopped_sweep_keeps_the_finished_points_and_stops_its_workers(tmp_path, signum):
    out = tmp_path / "out"
    sweeping = start_sweep(write_config(tmp_path, STOPPED), out, "--workers", "2")
    try:
        wait_until(lambda: len(list(out.glob("*.mcap"))) == 2, 120, "the two short points")
        time.sleep(1.0)  # the long point is well under way
        workers = descendants(sweeping.pid)
        sweeping.send_signal(signum)
        stdout, stderr = sweeping.communicate(timeout=30)  # not the hours the long point would take
    finally:
        sweeping.kill()
    assert sweeping.returncode == 130 and "Traceback" not in stderr, stderr
    entries = index_entries(out)
    finished = sorted(name for name, entry in entries.items() if entry["status"] == "ok")
    assert finished == sorted(p.name for p in out.glob("*.mcap")) and len(finished) == 2
    assert entries[LONG_POINT]["status"] == "pending" and not (out / LONG_POINT).exists()
    assert f"2 of 3 points recorded in {out}/" in stderr and "rerun the same sweep to resume" in stderr, stderr
    assert hidden_files(out) == []
    wait_until(lambda: not any(alive(pid) for pid in workers), 10, "the worker processes to end")


def folder_of_length(parent: Path, length: int) -> Path:
    """A new folder under ``parent`` whose path has exactly ``length`` bytes."""
    short = Path(tempfile.mkdtemp(prefix="d", dir=parent))
    folder = short / ("x" * (length - len(os.fsencode(short)) - 1))
    folder.mkdir()
    return folder


@pytest.fixture
def scratch(request, tmp_path):
    """A TMPDIR for a sweep: a short one, where the workers start from multiprocessing's
    forkserver, or one too deep for the forkserver's Unix socket, where they are spawned."""
    top = Path(tempfile.mkdtemp(prefix="driftlab-test-", dir="/tmp"))
    try:
        yield top if request.param == "forkserver" else folder_of_length(top, 107)
    finally:
        shutil.rmtree(top, ignore_errors=True)


# 75 = 107 bytes for a Unix socket's path (Linux's sun_path, less its NUL), less the 32 of
# "/pymp-XXXXXXXX/listener-XXXXXXXX" below TMPDIR
@pytest.mark.parametrize("length, method", [(75, "forkserver"), (76, "spawn")])
def test_a_sweep_runs_under_any_tmpdir(tmp_path, monkeypatch, length, method):
    """At the longest TMPDIR the forkserver is chosen for, it starts (a CI run whose TMPDIR
    was deeper failed with "AF_UNIX path too long"); one byte deeper, the workers are spawned."""
    deep = folder_of_length(Path("/tmp"), length)
    try:
        monkeypatch.setattr(tempfile, "tempdir", str(deep))
        assert sweep._start_method() == method
        result = subprocess.run([PYTHON, "-m", "simulate.cli", "sweep", str(write_config(tmp_path, QUICK)),
                                 "--out", str(tmp_path / "out"), "--workers", "2"], capture_output=True,
                                text=True, timeout=120, env=os.environ | {"TMPDIR": str(deep)})
        assert result.returncode == 0 and "Traceback" not in result.stderr, result.stderr
        assert len(list((tmp_path / "out").glob("*.mcap"))) == 2
    finally:
        shutil.rmtree(deep.parent, ignore_errors=True)


@pytest.mark.parametrize("scratch", ["forkserver", "spawn"], indirect=True)
def test_the_workers_of_a_killed_sweep_end_with_it(tmp_path, scratch):
    """SIGKILL gives the sweep no chance to stop its workers: each ends by itself when the
    pipe from the sweep closes, the idle one (its short point done) and the busy one (in the
    middle of a point of hours) alike, and the busy one removes its temporary folder."""
    out = tmp_path / "out"
    config = write_config(tmp_path, STOPPED.replace("duration = [1, 2, 100000]", "duration = [1, 100000]"))
    sweeping = subprocess.Popen([PYTHON, "-m", "simulate.cli", "sweep", str(config), "--out", str(out),
                                 "--workers", "2"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                env=os.environ | {"TMPDIR": str(scratch)})  # the workers' temporary folders
    try:
        wait_until(lambda: len(list(out.glob("*.mcap"))) == 1, 120, "the short point")
        wait_until(lambda: list(scratch.glob("driftlab-sweep-*")), 30, "the long point to start")
        left = descendants(sweeping.pid)  # the two workers, the resource tracker (and the forkserver)
        assert len(left) >= 3, left
        sweeping.kill()
        sweeping.wait(timeout=30)
        wait_until(lambda: not any(alive(pid) for pid in left), 5, "the sweep's processes to end")
    finally:
        sweeping.kill()
        for pid in left if "left" in locals() else ():
            if alive(pid):
                os.kill(pid, signal.SIGKILL)
    # (the killed sweep's own pymp-* folder, multiprocessing's, stays: nobody is left to remove it)
    assert list(scratch.glob("driftlab-sweep-*")) == []


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_a_rerun_resumes_skipping_the_points_already_recorded(tmp_path):
    out = tmp_path / "out"
    first = sweep_cli(write_config(tmp_path, QUICK), out, "--workers", "2")
    assert first.returncode == 0, first.stderr
    before = {p.name: p.stat().st_mtime_ns for p in out.glob("*.mcap")}
    assert len(before) == 2
    # the same two points and a third: only the third is computed
    wider = QUICK.replace("rtol = [1e-4, 1e-6]", "rtol = [1e-4, 1e-6, 1e-8]")
    second = sweep_cli(write_config(tmp_path, wider), out, "--workers", "2")
    assert second.returncode == 0, second.stderr
    assert "2 of 3 points already recorded" in second.stdout + second.stderr
    assert {name: (out / name).stat().st_mtime_ns for name in before} == before  # not rewritten
    entries = index_entries(out)
    assert len(entries) == 3 and all(entry["status"] == "ok" for entry in entries.values())
    assert {analyze.load(out / name).metadata["rtol"] for name in entries} == {"0.0001", "1e-06", "1e-08"}
    assert "3 of 3 points recorded" in second.stdout


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_a_rerun_with_another_config_mixes_nothing_stale_into_its_index(tmp_path):
    out = tmp_path / "out"
    wider = QUICK.replace("rtol = [1e-4, 1e-6]", "rtol = [1e-4, 1e-6, 1e-8]")
    assert sweep_cli(write_config(tmp_path, wider), out, "--workers", "2").returncode == 0
    # the same file names for two of its points, but another duration: nothing is skipped
    other = QUICK.replace("duration = 1", "duration = 2")
    result = sweep_cli(write_config(tmp_path, other), out, "--workers", "2")
    assert result.returncode == 0, result.stderr
    assert "already recorded" not in result.stdout + result.stderr
    entries = index_entries(out)
    assert sorted(entries) == ["pendulum_acceleration_RK45_rtol1e-04.mcap", "pendulum_acceleration_RK45_rtol1e-06.mcap"]
    assert all(entry["duration"] == 2.0 for entry in entries.values())
    assert all(analyze.load(out / name).data["t"].iloc[-1] == 2.0 for name in entries)
    # the first sweep's third recording is left as it was, and said to be no point of this one
    assert (out / "pendulum_acceleration_RK45_rtol1e-08.mcap").exists()
    assert "1 recording in" in result.stdout and "not a point of this sweep" in result.stdout


# -- item 16: the Dask scheduler dies in the middle of a sweep ----------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_a_sweep_that_loses_its_scheduler_says_how_many_points_were_recorded(tmp_path):
    pytest.importorskip("distributed")
    dask = os.path.join(os.path.dirname(PYTHON), "dask")
    address = f"tcp://127.0.0.1:{_free_port()}"
    logs = []

    def start(*args):
        logs.append(open(tmp_path / f"dask{len(logs)}.log", "w"))
        return subprocess.Popen([dask, *args], stdout=logs[-1], stderr=subprocess.STDOUT, cwd=tmp_path,
                                start_new_session=True)

    scheduler = start("scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1], "--no-dashboard")
    worker = start("worker", address, "--host", "127.0.0.1", "--nthreads", "2", "--no-dashboard",
                   "--local-directory", str(tmp_path))
    out = tmp_path / "out"
    sweeping = None
    try:
        import distributed
        with distributed.Client(address, timeout="30s") as client:
            client.wait_for_workers(1, timeout=60)
        config = STOPPED.replace("duration = [1, 2, 100000]", "duration = [1, 2, 100000, 100001]")
        sweeping = start_sweep(write_config(tmp_path, config), out, "--scheduler", address)
        wait_until(lambda: len(list(out.glob("*.mcap"))) == 2, 120, "the two short points")
        scheduler.kill()
        stdout, stderr = sweeping.communicate(timeout=90)
    finally:
        for process in (sweeping, worker, scheduler):
            if process is not None and process.poll() is None:
                os.killpg(process.pid, signal.SIGKILL) if process is not sweeping else process.kill()
                process.wait(timeout=30)
        for log in logs:
            log.close()
    assert sweeping.returncode == 3, stderr
    assert "Traceback" not in stderr and "Error" not in stderr.replace("error:", ""), stderr
    entries = index_entries(out)
    recorded = sorted(name for name, entry in entries.items() if entry["status"] == "ok")
    assert recorded == sorted(p.name for p in out.glob("*.mcap")) and len(recorded) == 2
    lost = [entry for entry in entries.values() if entry["status"] != "ok"]
    assert len(lost) == 2 and all("scheduler" in entry["reason"] for entry in lost)
    assert f"sweep: 2 of 4 points recorded in {out}/" in stdout, stdout
