"""The cost of recording a MuJoCo run (simulate/mujoco.py): a 10^5-step four-bar
(examples/four-bar.xml) stepped by ``mj_step`` in a Python loop, with ``MujocoRecorder.sample()``
after every step (the file written whole, closing included), against the same loop without
it, timed alternately in the same run. The ratio is loop / recording overhead: at least 4
means the recording costs at most 0.25x MuJoCo's own loop (issue 22). A second row times the
logging API alone writing the same rows (``append_block`` of the recorded values, the
description's formulas, MCAP encoding and zstd): the floor under the recording's cost."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

STEPS = 100_000


def _loop(model, steps: int, path: Path | None) -> tuple[float, float]:
    """(wall time, CPU time of the process: every thread, the compressing one too)."""
    import mujoco

    from simulate.mujoco import MujocoRecorder

    data = mujoco.MjData(model)
    step = mujoco.mj_step
    start, cpu = time.perf_counter(), time.process_time()
    if path is None:
        for _ in range(steps):
            step(model, data)
    else:
        with MujocoRecorder(model, data, path, overwrite=True) as recorder:
            sample = recorder.sample
            for _ in range(steps):
                step(model, data)
                sample()
    return time.perf_counter() - start, time.process_time() - cpu


def run(quick: bool) -> list[dict]:
    from simulate.mujoco import load_model

    model = load_model(Path(__file__).resolve().parents[1] / "examples" / "four-bar.xml")
    steps = STEPS // 10 if quick else STEPS
    bare, recorded = [], []
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "four-bar.mcap"
        for _ in range(2 if quick else 5):  # alternately, so that the machine's load falls on both alike
            bare.append(_loop(model, steps, None))
            recorded.append(_loop(model, steps, path))
        import analyze
        from simulate.log import open_recording
        from simulate.mujoco import Layout

        layout = Layout(model)
        run = analyze.load(path)
        description = layout.description()
        columns = [list(getattr(description, role)) for role in ("coordinates", "velocities", "reactions", "measured")]
        T, (Q, V, R, M) = run.data["t"].to_numpy(), (run.data[c].to_numpy() for c in columns)
        writes = []
        for _ in range(2 if quick else 5):
            start = time.perf_counter()
            with open_recording(Path(folder) / "again.mcap", description, simulator=layout.simulator(),
                                overwrite=True) as rec:
                rec.append_block(T, Q, V, reactions=R, measured=M)
            writes.append(time.perf_counter() - start)
    (loop, loop_cpu), (with_recording, recording_cpu) = min(bare), min(recorded)
    overhead, overhead_cpu = with_recording - loop, recording_cpu - loop_cpu
    write = min(writes)
    print(f"mujoco: {steps} steps, mj_step loop {loop:.3f} s, recorded {with_recording:.3f} s: the recording costs "
          f"{overhead / loop:.3f}x the loop (CPU time, all threads: {overhead_cpu / loop_cpu:.3f}x), of which writing "
          f"the rows alone {write / loop:.3f}x")
    return [{"benchmark": f"mujoco record {steps:.0e} steps", "driftlab": overhead, "baseline": loop, "unit": "s",
             "ratio": loop / overhead if overhead > 0 else float("inf"),
             "against": "MuJoCo's own mj_step loop (driftlab: the recording's extra time; >= 4: at most 0.25x)"},
            {"benchmark": f"mujoco rows written {steps:.0e}", "driftlab": write, "baseline": loop, "unit": "s",
             "ratio": loop / write, "against": "MuJoCo's own mj_step loop (driftlab: the logging API writing the same "
             "rows, no MuJoCo)"}]
