"""The cost of recording a MuJoCo run (simulate/mujoco.py): a 10^5-step four-bar
(examples/four-bar.xml) stepped by ``mj_step`` in a Python loop, with ``MujocoRecorder.sample()``
after every step, from the recorder's construction to the file written whole (``close``
included), against the same loop without it, timed alternately in the same run. Measured in
wall time and in CPU time (``time.process_time``: every thread of the process, the chunk
thread that compresses and checksums too). The ratio is loop / recording overhead: at least 4
means the recording costs at most 0.25x MuJoCo's own loop (issue 22). Rows: the default
recording (zstd chunks) and one with ``compression="none"``, both in wall and CPU time, and
the default recording in the simulating thread's own CPU time (``time.thread_time``: what the
loop pays where the chunk thread has a core of its own; on a loaded machine the chunk thread's
work competes with it, which the wall row shows).
Printed besides (not rows): ``sample()`` alone, its blocks never written, and the logging
API alone writing the same rows (``append_block``, formulas, MCAP encoding, zstd)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

STEPS = 100_000


def _loop(model, steps: int, path: Path | None, compression: str = "zstd",
          write: bool = True) -> tuple[float, float, float]:
    """(wall time, CPU time of the process, CPU time of this thread) of ``steps`` mj_step calls,
    each followed by a sample unless ``path`` is None; ``write=False``: the samples only, every
    full block dropped."""
    import mujoco

    from simulate.mujoco import MujocoRecorder

    data = mujoco.MjData(model)
    step = mujoco.mj_step
    start, cpu, own = time.perf_counter(), time.process_time(), time.thread_time()
    if path is None:
        for _ in range(steps):
            step(model, data)
    else:
        with MujocoRecorder(model, data, path, overwrite=True, compression=compression) as recorder:
            if not write:  # a full block starts over instead of being written (nothing is written)
                recorder._full = lambda: recorder._restart(0)
            sample = recorder.sample
            for _ in range(steps):
                step(model, data)
                sample()
            if not write:
                recorder.abort()
    return time.perf_counter() - start, time.process_time() - cpu, time.thread_time() - own


def run(quick: bool) -> list[dict]:
    from simulate.mujoco import load_model

    model = load_model(Path(__file__).resolve().parents[1] / "examples" / "four-bar.xml")
    steps = STEPS // 10 if quick else STEPS
    kinds = ("bare", "zstd", "none", "samples")
    times: dict[str, list[tuple[float, float, float]]] = {kind: [] for kind in kinds}
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "four-bar.mcap"
        for _ in range(2 if quick else 5):  # alternately, so that the machine's load falls on all alike
            times["bare"].append(_loop(model, steps, None))
            times["zstd"].append(_loop(model, steps, path, "zstd"))
            times["none"].append(_loop(model, steps, path, "none"))
            times["samples"].append(_loop(model, steps, path, write=False))
        _loop(model, steps, path, "zstd")
        import analyze
        from simulate.log import open_recording
        from simulate.mujoco import Layout

        layout = Layout(model)
        recorded = analyze.load(path)
        description = layout.description()
        columns = [list(getattr(description, role)) for role in ("coordinates", "velocities", "reactions", "measured")]
        T, (Q, V, R, M) = recorded.data["t"].to_numpy(), (recorded.data[c].to_numpy() for c in columns)
        writes = []
        for _ in range(2 if quick else 5):
            start, cpu = time.perf_counter(), time.process_time()
            with open_recording(Path(folder) / "again.mcap", description, simulator=layout.simulator(),
                                overwrite=True) as rec:
                rec.append_block(T, Q, V, reactions=R, measured=M)
            writes.append((time.perf_counter() - start, time.process_time() - cpu))
    # the minimum of each measure over the repetitions: the least disturbed by others' load
    best = {kind: tuple(min(v[i] for v in values) for i in range(3)) for kind, values in times.items()}
    loop, loop_cpu, loop_own = best["bare"]
    over = {kind: (best[kind][0] - loop, best[kind][1] - loop_cpu, best[kind][2] - loop_own) for kind in kinds[1:]}
    write = (min(w for w, _ in writes), min(c for _, c in writes))
    print(f"mujoco: {steps} steps, mj_step loop {loop:.3f} s wall, {loop_cpu:.3f} s CPU; the recording costs, "
          "wall / CPU (every thread): "
          f"zstd chunks {over['zstd'][0] / loop:.3f}x / {over['zstd'][1] / loop_cpu:.3f}x, uncompressed "
          f"{over['none'][0] / loop:.3f}x / {over['none'][1] / loop_cpu:.3f}x; of which sample() alone "
          f"{over['samples'][0] / loop:.3f}x / {over['samples'][1] / loop_cpu:.3f}x; the logging API writing the "
          f"rows alone {write[0] / loop:.3f}x / {write[1] / loop_cpu:.3f}x; the simulating thread's own CPU time "
          f"(loop {loop_own:.3f} s): zstd {over['zstd'][2] / loop_own:.3f}x, uncompressed "
          f"{over['none'][2] / loop_own:.3f}x, sample() alone {over['samples'][2] / loop_own:.3f}x")
    rows = []
    for kind, what in (("zstd", "zstd chunks"), ("none", "chunks uncompressed")):
        for clock, (baseline, extra) in (("wall", (loop, over[kind][0])), ("CPU", (loop_cpu, over[kind][1]))):
            rows.append({"benchmark": f"mujoco record {steps:.0e} steps, {what}, {clock}", "driftlab": extra,
                         "baseline": baseline, "unit": "s", "ratio": baseline / extra if extra > 0 else float("inf"),
                         "against": f"MuJoCo's own mj_step loop, {clock} time (driftlab: the recording's extra "
                                    "time; >= 4: at most 0.25x)"})
    rows.append({"benchmark": f"mujoco record {steps:.0e} steps, zstd chunks, simulating thread's CPU",
                 "driftlab": over["zstd"][2], "baseline": loop_own, "unit": "s",
                 "ratio": loop_own / over["zstd"][2] if over["zstd"][2] > 0 else float("inf"),
                 "against": "MuJoCo's own mj_step loop, the thread's CPU time (time.thread_time; driftlab: the "
                            "recording's extra on the simulating thread, the chunk thread's work not counted)"})
    return rows
