"""MuJoCo's ``mj_step`` called from compiled code, each step's recorded quantities copied into
a block of rows there: the loop of ``simulate mujoco`` (``simulate.mujoco.record_steps``),
which otherwise pays a Python call and a ``numpy.take`` per step (docs/mujoco.md).

Nothing here imports MuJoCo: ``steps`` takes the addresses of ``mj_step`` (in the library the
``mujoco`` package loaded) and of the ``mjModel``/``mjData`` as integers, and reads the recorded
quantities from a float64 view of ``mjData``'s memory at the positions the recorder chose, so
the function is cached by numba like the other kernels (no address is compiled into it)."""

from __future__ import annotations

from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic


@intrinsic
def _call_step(typingctx, function, model, data):
    """``((void (*)(const mjModel*, mjData*)) function)(model, data)``, the three given as int64."""
    def codegen(context, builder, signature, args):
        pointer = ir.IntType(8).as_pointer()
        step = builder.inttoptr(args[0], ir.FunctionType(ir.VoidType(), [pointer, pointer]).as_pointer())
        builder.call(step, [builder.inttoptr(args[1], pointer), builder.inttoptr(args[2], pointer)])
        return context.get_dummy_value()
    return types.void(types.int64, types.int64, types.int64), codegen


@njit(cache=True, nogil=True)
def steps(function, model, data, count, memory, index, block, start):
    """``count`` calls of ``mj_step`` (at ``function``), each followed by row ``start + i`` of
    ``block`` filled with ``memory[index]``, as ``MujocoRecorder.sample`` fills it. Without
    the GIL: the recording's chunk thread encodes the last block meanwhile."""
    for i in range(start, start + count):
        _call_step(function, model, data)
        row = block[i]
        for j in range(index.size):
            row[j] = memory[index[j]]
