"""``simulate ... --rerun``: stream a run to a Rerun viewer while it is computed.

The scene, the time series and the blueprint are ``analyze replay``'s, sent block by block
(``analyze.replay.RunStream``) as the run hands its recorded rows on::

    from simulate.live import LiveRerun      # imports rerun: only when --rerun is given
    parameters = {prm.name: value for prm, value in zip(prepared.model.parameters, prepared.p)}
    with LiveRerun(prepared.model.name, prepared.model.fields, run_label, parameters=parameters,
                   description=prepared.model.description) as live:
        outcome = execute(prepared, live.write)   # blocks of rows, shape (n, len(fields)), t first

(or ``live.write(rows)`` from any ``on_rows`` callback, then ``live.close()``). By default a
viewer is spawned. Without a display, ``spawn=False, rrd_path="run.rrd"`` streams to that file
instead (written under a temporary name, in place once ``close`` returns); with both, to the
viewer and the file.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import rerun as rr

from analyze import replay
from analyze.description import describe

FLUSH_TIMEOUT_S = 10.0


class LiveRerun:
    """A run's recorded rows -> a Rerun recording, block by block."""

    def __init__(self, model_name: str, fields: Sequence[str], run_label: str, *,
                 parameters: Mapping[str, float] | None = None, metadata: Mapping[str, str] | None = None,
                 description: Mapping, spawn: bool = True, rrd_path: str | Path | None = None):
        # what is drawn comes from the model's description (docs/model-description.md), as in a replay
        self.description = describe(description, fields)
        self.model, self.fields, self.label = model_name, tuple(fields), run_label
        parameters = {prm.name: prm.default for prm in self.description.parameters} | dict(parameters or {})
        self.samples = 0
        self._path = None if rrd_path is None else Path(rrd_path)
        self._temporary = None if self._path is None else self._path.with_name(f".{self._path.name}.{os.getpid()}.tmp")
        if self._path is not None:
            replay.check_rrd_path(self._path)
        self.recording = replay.new_stream()
        if spawn:  # the viewer, then the stream to it through a gRPC sink (and to the file)
            viewer = Path(sys.executable).with_name("rerun")  # rerun-sdk's, even if its folder is not on PATH
            rr.spawn(connect=False, recording=self.recording, executable_path=str(viewer) if viewer.exists() else None)
            self.recording.set_sinks(rr.GrpcSink(), *([rr.FileSink(self._temporary)] if self._temporary else []))
        elif self._temporary is not None:
            self.recording.save(self._temporary)
        else:
            raise ValueError("LiveRerun needs spawn=True or an rrd_path")
        self.stream = replay.RunStream(self.recording, self.description, run_label, parameters, metadata)

    def write(self, rows: np.ndarray) -> None:
        """Send a block of recorded rows (shape (n, len(fields)), column order ``fields``)."""
        rows = np.asarray(rows, dtype=float)
        if rows.ndim != 2 or rows.shape[1] != len(self.fields):
            raise ValueError(f"rows must have shape (n, {len(self.fields)}), got {rows.shape}")
        if not len(rows):
            return
        self.stream.send({name: rows[:, i] for i, name in enumerate(self.fields)})
        self.samples += len(rows)

    def close(self, complete: bool = True) -> None:
        """Flush everything to the viewer and the file; the .rrd is in place once this returns
        (``complete=False``, for an interrupted run: the temporary file is removed instead)."""
        try:  # bounded: a viewer that never came up (no display) or was closed must not hang the run
            self.recording.flush(timeout_sec=FLUSH_TIMEOUT_S)
        except RuntimeError as error:  # what did not reach the viewer is lost; the file sink is unaffected
            logging.getLogger(__name__).warning("rerun viewer: %s", error)
        finally:
            self.recording.disconnect()
            if self._temporary is not None:
                if complete and self._temporary.exists():
                    os.replace(self._temporary, self._path)
                else:
                    self._temporary.unlink(missing_ok=True)
                self._temporary = None

    def __enter__(self) -> LiveRerun:
        return self

    def __exit__(self, exc_type, *_) -> None:
        self.close(complete=exc_type is None)



__all__ = ["LiveRerun"]
