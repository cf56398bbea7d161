"""``simulate sweep``: a TOML grid validated whole before anything runs, one recording per
point plus an index, in parallel locally or on a real Dask cluster, and a lost worker
that loses one point at most."""

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import SCHEDULER_TIMEOUT

import analyze
from simulate import UsageError, sweep

GRID = """
[sweep]
models = ["pendulum"]
formulations = ["acceleration", "projection"]
rtol = [1e-4, 1e-6]

[pendulum]
v0 = [1.0, 4.0]
duration = 5
"""
VICTIM = "pendulum_projection_RK45_rtol1e-04_v0=4.mcap"  # the point the test hook kills
KILL_HOOK = Path(__file__).with_name("sweep_kill")  # its sitecustomize.py: the hook, which simulate knows nothing of


def killing(point: str, once: Path | None = None) -> dict[str, str]:
    """The environment in which a sweep's worker about to compute ``point`` kills its own
    process (tests/sweep_kill/sitecustomize.py); with ``once``, only while that file does
    not exist. The sweep's processes start with it, so its workers import the hook."""
    path = os.pathsep.join(filter(None, [str(KILL_HOOK), os.environ.get("PYTHONPATH")]))
    return {"PYTHONPATH": path, "DRIFTLAB_TEST_KILL_POINT": point,
            **({"DRIFTLAB_TEST_KILL_POINT_ONCE": str(once)} if once else {})}


def run_sweep_cli(tmp_path, config: str, *args: str, env: dict | None = None, name="sweep.toml",
                  timeout_s: float | None = None):
    """``simulate sweep`` in a fresh process; ``timeout_s``: its scheduler timeout (default 10 s)."""
    path = tmp_path / name
    path.write_text(config)
    program = ["-m", "simulate.cli"] if timeout_s is None else ["-c", SCHEDULER_TIMEOUT, str(timeout_s)]
    return subprocess.run([sys.executable, *program, "sweep", str(path), "--out", str(tmp_path / "out"), *args],
                          capture_output=True, text=True, timeout=300, env={**os.environ, **(env or {})})


def index(tmp_path) -> dict[str, dict]:
    entries = json.loads((tmp_path / "out" / sweep.INDEX).read_text())["points"]
    return {entry["file"]: entry for entry in entries}


BAD = [
    ("[sweep]\nmodels = ['pendulum']\n[pendulum]\nv0 = nan\n", "sweep.toml: [pendulum] v0: must be a finite number, got nan"),
    ("[sweep]\nmodels = ['pendulum']\n[pendulum]\nv0 = [1.0, inf]\n", "[pendulum] v0: must be a finite number, got inf"),
    ("[sweep]\nmodels = ['pendulum']\n[pendulum]\nbogus = 1\n", "[pendulum] bogus: unknown key"),
    ("[sweep]\nmodels = ['pendulum']\n[pendulum]\nv0 = 'fast'\n", "[pendulum] v0: must be a number, got 'fast'"),
    ("[sweep]\nmodels = ['pendulum']\n[pendulum]\nv0 = []\n", "[pendulum] v0: an empty list"),
    ("[sweep]\nmodels = ['pendulum']\n[pendelum]\nv0 = 1\n", "unknown section [pendelum]"),
    ("[sweep]\nmodels = ['pendulum']\n[vehicle]\nmass = 2\n", "unknown section [vehicle]"),
    ("[sweep]\nmodels = ['rocket']\n", "[sweep] models: unknown model 'rocket'"),
    ("[sweep]\nmodels = ['pendulum']\nformulations = ['magic']\n", "[sweep] formulations: unknown formulation 'magic'"),
    ("[sweep]\nmodels = ['pendulum']\nrtol = '1e-6'\n", "[sweep] rtol: must be a number, got '1e-6'"),
    ("[sweep]\nmodels = ['pendulum']\nrtol = true\n", "[sweep] rtol: must be a number, got True"),
    ("[sweep]\nformulations = ['acceleration']\n", "[sweep] models: missing"),
    ("[pendulum]\nv0 = 1\n", "missing the [sweep] section"),
    ("[sweep]\nmodels = ['pendulum']\nomega = 3\n", "[sweep] omega: none of the formulations"),
    ("[sweep\nmodels = 1\n", "invalid TOML"),
    # points that simulate itself refuses, named by the point
    ("[sweep]\nmodels = ['pendulum']\n[pendulum]\nlength = [1.0, -1.0]\n", "length=-1: length must be > 0, got -1.0"),
    ("[sweep]\nmodels = ['pendulum']\nrtol = [1e-6, 0]\n", "rtol must be a finite number > 0, got 0.0"),
    ("[sweep]\nmodels = ['pendulum']\nformulations = ['velocity']\nmethod = 'RK45'\n", "unknown method 'RK45'"),
    ("[sweep]\nmodels = ['pendulum']\n[pendulum]\nx0 = 0.5\n", "inconsistent initial state"),
]


@pytest.mark.parametrize("config, message", BAD, ids=[m for _, m in BAD])
def test_bad_config_is_refused_naming_the_field_and_the_value(tmp_path, config, message):
    (tmp_path / "sweep.toml").write_text(config)
    with pytest.raises(UsageError) as error:
        sweep.load(tmp_path / "sweep.toml")
    assert str(error.value).startswith("sweep.toml: ") and message in str(error.value)
    assert "\n" not in str(error.value)


@pytest.mark.parametrize("config, message", [BAD[0], BAD[-4]], ids=["field", "point"])
def test_bad_config_exits_2_with_one_line_and_nothing_written(tmp_path, config, message):
    result = run_sweep_cli(tmp_path, config)
    assert result.returncode == 2, result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert result.stderr.startswith("simulate: error: sweep.toml: ") and message in result.stderr, result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.toml"]  # no output folder



@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_an_unreachable_scheduler_is_bad_input_and_nothing_is_written(tmp_path):
    port = _free_port()  # nobody listens there: distributed retries until the timeout (1 s here)
    result = run_sweep_cli(tmp_path, GRID, "--scheduler", f"tcp://127.0.0.1:{port}", timeout_s=1)
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert "cannot reach the Dask scheduler" in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.toml"]


def test_workers_must_be_positive(tmp_path):
    result = run_sweep_cli(tmp_path, GRID, "--workers", "0")
    assert result.returncode == 2 and "--workers must be >= 1, got 0" in result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.toml"]

def test_the_grid_is_the_product_of_the_lists(tmp_path):
    (tmp_path / "s.toml").write_text("""
[sweep]
models = ["pendulum", "vehicle"]
formulations = ["acceleration", "baumgarte", "ggl"]
rtol = [1e-4, 1e-6]
omega = [1.0, 3.0]
duration = 2

[pendulum]
v0 = [1.0, 2.0, 3.0]
length = 2
duration = 3

[vehicle]
rtol = 1e-5
vx0 = 0.0
""")
    points = sweep.load(tmp_path / "s.toml")
    pendulum = [p for p in points if p.run.model == "pendulum"]
    vehicle = [p for p in points if p.run.model == "vehicle"]
    # pendulum: (acceleration + 2 baumgarte omegas + ggl) x 2 rtol x 3 v0; omega only where it applies
    assert len(pendulum) == 4 * 2 * 3
    # vehicle: ggl needs a position constraint and is left out, as in the study; rtol fixed by its section
    assert len(vehicle) == 3 and {p.run.rtol for p in vehicle} == {1e-5}
    assert {p.run.duration for p in pendulum} == {3.0} and {p.run.duration for p in vehicle} == {2.0}
    assert all(p.run.parameters["length"] == 2.0 for p in pendulum)
    assert all(p.run.initial_state == {"vx": 0.0} for p in vehicle)
    assert all(p.run.formulation_options == {} for p in points if p.run.formulation != "baumgarte")
    assert len({p.file for p in points}) == len(points)
    assert "pendulum_baumgarte-omega3-zeta1_RK45_rtol1e-06_v0=2.mcap" not in {p.file for p in points}
    assert "pendulum_baumgarte-omega3_RK45_rtol1e-06_v0=2.mcap" in {p.file for p in points}


def test_names_that_round_alike_are_made_unique(tmp_path):
    (tmp_path / "s.toml").write_text("[sweep]\nmodels = ['pendulum']\nrtol = [1.1e-4, 1.2e-4]\n")
    files = [p.file for p in sweep.load(tmp_path / "s.toml")]
    assert files == ["pendulum_acceleration_RK45_rtol1e-04_1.mcap", "pendulum_acceleration_RK45_rtol1e-04_2.mcap"]


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_local_sweep_records_every_point_with_an_index(tmp_path):
    result = run_sweep_cli(tmp_path, GRID, "--workers", "2")
    assert result.returncode == 0, result.stderr
    entries = index(tmp_path)
    assert len(entries) == 8 and all(e["status"] == "ok" for e in entries.values())
    assert entries[VICTIM]["parameters"] == {"v0": 4.0} and entries[VICTIM]["rtol"] == 1e-4
    recordings = analyze.load_all([tmp_path / "out"])  # the folder, index and all, is what analyze reads
    assert sorted(r.path.name for r in recordings) == sorted(entries)
    by_name = {r.path.name: r for r in recordings}
    assert by_name[VICTIM].parameters["v0"] == 4.0 and by_name[VICTIM].formulation == "projection"
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]  # no partial files



@pytest.mark.slow
def test_analyze_report_takes_the_sweep_folder(tmp_path, cli):
    assert run_sweep_cli(tmp_path, GRID, "--workers", "2").returncode == 0
    result = cli("analyze", "report", str(tmp_path / "out"), "--out", str(tmp_path / "report"))
    if "invalid choice: 'report'" in result.stderr:
        pytest.skip("analyze report is not there yet")
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "report" / "report.md").exists()

@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_a_failed_point_is_recorded_as_failed_and_the_rest_go_on(tmp_path):
    config = "[sweep]\nmodels = ['pendulum']\nformulations = ['velocity-naive', 'acceleration']\nduration = 2\n"
    result = run_sweep_cli(tmp_path, config, "--workers", "2")
    assert result.returncode == 3, result.stderr
    entries = index(tmp_path)
    assert entries["pendulum_velocity-naive_RK45_rtol1e-03.mcap"]["status"] == "failed"
    assert "singular" in entries["pendulum_velocity-naive_RK45_rtol1e-03.mcap"]["reason"]
    assert entries["pendulum_acceleration_RK45_rtol1e-03.mcap"]["status"] == "ok"
    assert (tmp_path / "out" / "pendulum_velocity-naive_RK45_rtol1e-03.mcap").exists()


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_a_killed_local_worker_costs_one_retry(tmp_path):
    marker = tmp_path / "killed-once"
    result = run_sweep_cli(tmp_path, GRID, "--workers", "2",
                           env=killing(VICTIM, once=marker))
    assert result.returncode == 0, result.stderr
    assert marker.exists()  # the hook did kill a worker
    entries = index(tmp_path)
    assert all(e["status"] == "ok" for e in entries.values())
    assert entries[VICTIM]["attempts"] == 2


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_a_point_that_kills_its_worker_twice_is_marked_failed(tmp_path):
    result = run_sweep_cli(tmp_path, GRID, "--workers", "2", env=killing(VICTIM))
    assert result.returncode == 3, result.stderr
    entries = index(tmp_path)
    assert entries.pop(VICTIM)["reason"] == sweep.LOST_TWICE
    assert len(entries) == 7 and all(e["status"] == "ok" for e in entries.values())


# ---------------------------------------------------------------- a real Dask cluster on loopback


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(process: subprocess.Popen) -> None:
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)  # its own session: the worker's children too
            process.wait(timeout=15)


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory, request):
    """A scheduler and two workers (each under a nanny, which restarts a killed worker
    process), as real processes on 127.0.0.1. The scheduler gives up on a task at its
    first lost worker (allowed-failures 0), so the sweep's own retry is what is tested,
    and hands each one-thread worker one task at a time (worker-saturation 1), so only
    the point that kills a worker is charged; the workers carry the test hook that kills
    the one running VICTIM."""
    distributed = pytest.importorskip("distributed")
    folder = tmp_path_factory.mktemp("dask")
    dask = os.path.join(os.path.dirname(sys.executable), "dask")
    address = f"tcp://127.0.0.1:{_free_port()}"
    env = {**os.environ, "DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES": "0",
           "DASK_DISTRIBUTED__SCHEDULER__WORKER_SATURATION": "1.0", **killing(VICTIM)}
    processes = []
    request.addfinalizer(lambda: [_stop(p) for p in reversed(processes)])

    def start(*args):
        log = open(folder / f"{len(processes)}.log", "w")
        processes.append(subprocess.Popen([dask, *args], stdout=log, stderr=subprocess.STDOUT, env=env,
                                          cwd=folder, start_new_session=True))

    start("scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1], "--no-dashboard")
    for _ in range(2):
        start("worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-dashboard",
              "--local-directory", str(folder))
    with distributed.Client(address, timeout="30s") as client:
        client.wait_for_workers(2, timeout=60)
    return address


@pytest.mark.slow
def test_dask_sweep_survives_a_killed_worker(tmp_path, dask_cluster):
    """A worker process is killed (SIGKILL) in the middle of the sweep; the other worker
    (and the nanny's replacement) finish it, and every point is recorded."""
    import distributed

    config = GRID.replace("v0 = [1.0, 4.0]", "v0 = [1.0, 2.0]").replace("duration = 5", "duration = 300")
    path = tmp_path / "sweep.toml"
    path.write_text(config)
    sweeping = subprocess.Popen([sys.executable, "-m", "simulate.cli", "sweep", str(path), "--out",
                                 str(tmp_path / "out"), "--scheduler", dask_cluster],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while not list((tmp_path / "out").glob("*.mcap")) and time.monotonic() < deadline:
            time.sleep(0.05)  # until the first point is in: the sweep is under way
        with distributed.Client(dask_cluster, timeout="10s") as client:
            pids = list(client.run(os.getpid).values())  # the worker processes, not their nannies
        assert sweeping.poll() is None and len(list((tmp_path / "out").glob("*.mcap"))) < 8
        os.kill(pids[0], signal.SIGKILL)
        stdout, stderr = sweeping.communicate(timeout=120)
    finally:
        if sweeping.poll() is None:
            sweeping.kill()
    assert sweeping.returncode == 0, stderr
    entries = index(tmp_path)
    assert len(entries) == 8 and all(e["status"] == "ok" for e in entries.values()), entries
    assert len(list((tmp_path / "out").glob("*.mcap"))) == 8
    assert any(e["attempts"] == 2 for e in entries.values())  # the killed worker's point, rerun


@pytest.mark.slow
def test_dask_sweep_marks_a_point_lost_twice_failed(tmp_path, dask_cluster):
    result = run_sweep_cli(tmp_path, GRID, "--scheduler", dask_cluster)
    assert result.returncode == 3, result.stderr
    entries = index(tmp_path)
    assert entries.pop(VICTIM)["reason"] == sweep.LOST_TWICE
    assert len(entries) == 7 and all(e["status"] == "ok" and e["attempts"] == 1 for e in entries.values())
    assert len(list((tmp_path / "out").glob("*.mcap"))) == 7


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_the_sweep_benchmark_times_the_same_grid_both_ways():
    from benchmarks import sweep as benchmark

    sweep, ceiling = benchmark.run(quick=True)  # the sweep, and plain CPU-bound tasks timed alongside it
    for row in (sweep, ceiling):
        assert set(row) == {"benchmark", "driftlab", "baseline", "unit", "ratio", "against"}
        assert row["driftlab"] > 0 and row["baseline"] > 0 and row["ratio"] == row["baseline"] / row["driftlab"]
    assert sweep["benchmark"].startswith("sweep of") and f"{ceiling['ratio']:.2f}x" in sweep["against"]


def test_one_preload_run_per_kind_of_point():
    runs = [sweep.Run(model="pendulum", formulation=f, rtol=rtol, backend="scipy") for f in ("acceleration", "ggl")
            for rtol in (1e-4, 1e-6)] + [sweep.Run(model="vehicle", formulation="velocity-naive",
                                                   formulation_options={"on_singular": "lstsq"}, rtol=1e-3)]
    kinds = sweep.preload_runs(runs)
    assert [(kind["model"], kind["formulation"]) for kind in kinds] == [
        ("pendulum", "acceleration"), ("pendulum", "ggl"), ("vehicle", "velocity-naive")]
    assert kinds[2]["formulation_options"] == {"on_singular": "lstsq"} and kinds[0]["backend"] == "scipy"
    json.dumps(kinds)  # the forkserver reads them from its environment


def test_the_forkserver_preload_loads_each_kind_of_run_and_survives_a_bad_one():
    # what a local sweep's forkserver runs before it forks its workers: the kernels of the
    # points' runs loaded (a worker forked from it finds them), a run that cannot be done passed over
    kinds = [{"model": "pendulum", "formulation": "ggl", "formulation_options": {}, "backend": "ida-numba",
              "method": None},
             {"model": "no-such-model", "formulation": "ggl", "formulation_options": {}, "backend": None,
              "method": None}]
    check = ("import simulate.sweep_preload\n"
             "from simulate.kernels import templates\n"
             "print(sorted(templates._residual_callbacks))")
    done = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True, timeout=120,
                          env=os.environ | {"DRIFTLAB_SWEEP_PRELOAD": json.dumps(kinds)})
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[('pendulum', 'ggl')]" and done.stderr == ""
