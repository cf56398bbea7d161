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
    if path is None and compression == "nstep":
        step(model, data, nstep=steps)
    elif path is None:
        for _ in range(steps):
            step(model, data)
    elif compression.startswith("compiled"):
        with MujocoRecorder(model, data, path, overwrite=True, compression=compression.split(" ")[1]) as recorder:
            if not recorder.step(steps):
                raise RuntimeError("the compiled loop is not available here")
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
    times = time.perf_counter() - start, time.process_time() - cpu, time.thread_time() - own
    if path is not None:  # (not timed: a file replaced is freed first, which a new run does not pay)
        path.unlink(missing_ok=True)
    return times


def run(quick: bool) -> list[dict]:
    import mujoco

    from simulate.mujoco import MujocoRecorder, load_model

    model = load_model(Path(__file__).resolve().parents[1] / "examples" / "four-bar.xml")
    steps = STEPS // 10 if quick else STEPS
    # (path, compression) of each kind: None for MuJoCo's loops alone
    kinds = {"bare": (False, "zstd"), "nstep": (False, "nstep"), "zstd": (True, "zstd"), "none": (True, "none"),
             "samples": (True, "samples"), "compiled zstd": (True, "compiled zstd"),
             "compiled none": (True, "compiled none")}
    times: dict[str, list[tuple[float, float, float]]] = {kind: [] for kind in kinds}
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "four-bar.mcap"
        _loop(model, 10, path, "compiled zstd")  # numba's cache loaded (compiled on a machine's first run)
        for _ in range(2 if quick else 5):  # alternately, so that the machine's load falls on all alike
            for kind, (recorded, compression) in kinds.items():
                times[kind].append(_loop(model, steps, path if recorded else None,
                                         "zstd" if compression == "samples" else compression,
                                         write=compression != "samples"))
        with MujocoRecorder(model, mujoco.MjData(model), path) as recorder:  # the rows the logging API writes below
            recorder.step(steps)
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
    write = (min(w for w, _ in writes), min(c for _, c in writes))

    def extra(kind: str, baseline: str) -> tuple[float, float, float]:
        return tuple(best[kind][i] - best[baseline][i] for i in range(3))

    loop, loop_cpu, loop_own = best["bare"]
    over = {kind: extra(kind, "bare") for kind in ("zstd", "none", "samples")}
    over |= {kind: extra(kind, "nstep") for kind in ("compiled zstd", "compiled none")}
    nstep = best["nstep"]
    print(f"mujoco: {steps} steps. mj_step's Python loop {loop:.3f} s wall, {loop_cpu:.3f} s CPU; "
          f"mj_step(nstep=...) {nstep[0]:.3f} s wall, {nstep[1]:.3f} s CPU.\n"
          "  simulate mujoco's compiled loop (MujocoRecorder.step) against mj_step(nstep=...), wall / CPU "
          f"(every thread): zstd {over['compiled zstd'][0] / nstep[0]:.3f}x / {over['compiled zstd'][1] / nstep[1]:.3f}x, "
          f"uncompressed {over['compiled none'][0] / nstep[0]:.3f}x / {over['compiled none'][1] / nstep[1]:.3f}x\n"
          "  a Python loop with sample() after each mj_step, against the same loop without: "
          f"zstd {over['zstd'][0] / loop:.3f}x / {over['zstd'][1] / loop_cpu:.3f}x, uncompressed "
          f"{over['none'][0] / loop:.3f}x / {over['none'][1] / loop_cpu:.3f}x; of which sample() alone "
          f"{over['samples'][0] / loop:.3f}x / {over['samples'][1] / loop_cpu:.3f}x; the simulating thread's own "
          f"CPU time (loop {loop_own:.3f} s): zstd {over['zstd'][2] / loop_own:.3f}x, uncompressed "
          f"{over['none'][2] / loop_own:.3f}x, sample() alone {over['samples'][2] / loop_own:.3f}x\n"
          f"  the logging API writing the same rows alone: {write[0] / loop:.3f}x / {write[1] / loop_cpu:.3f}x "
          "of the Python loop")
    rows = []

    def add(name: str, kind: str, baseline: tuple[float, float, float], against: str, clocks=("wall", "CPU")):
        for clock in clocks:
            i = {"wall": 0, "CPU": 1, "thread": 2}[clock]
            rows.append({"benchmark": f"mujoco record {steps:.0e} steps, {name}, {clock}", "driftlab": over[kind][i],
                         "baseline": baseline[i], "unit": "s",
                         "ratio": baseline[i] / over[kind][i] if over[kind][i] > 0 else float("inf"),
                         "against": f"{against}, {clock} time (driftlab: the recording's extra time; >= 4: at "
                                    "most 0.25x)"})

    for kind, what in (("compiled zstd", "zstd chunks"), ("compiled none", "chunks uncompressed")):
        add(f"simulate mujoco's compiled loop, {what}", kind, nstep, "MuJoCo's own loop, mj_step(nstep=...)")
    for kind, what in (("zstd", "zstd chunks"), ("none", "chunks uncompressed")):
        add(f"sample() in a Python loop, {what}", kind, best["bare"], "the Python mj_step loop without sample()")
    add("sample() in a Python loop, zstd chunks, simulating thread's", "zstd", best["bare"],
        "the Python mj_step loop without sample(), time.thread_time (the chunk thread's work not counted)",
        clocks=("thread",))
    return rows
