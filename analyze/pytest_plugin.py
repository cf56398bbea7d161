"""A pytest plugin: a bounds file's checks as test items (docs/bounds.md).

    pytest --driftlab-bounds bounds.toml --driftlab-recordings recordings/

collects one test item per (recording, bound that applies to it), under the bounds file:

    bounds.toml::crane_acceleration_RK45_rtol1e-06.mcap::bound1-crane-acceleration-cable_residual

so that ``-k`` selects by model, formulation, method or residual (``-k "crane and
projection"``); a failure says what was measured against what. Installed as a ``pytest11``
entry point, the plugin is inert unless ``--driftlab-bounds`` is given: it only adds its
options. The recordings are measured once, while collecting (one in memory at a time);
each item then reports its bound's checks.
"""

from __future__ import annotations

import os
from collections import defaultdict
from pathlib import Path

import pytest

from analyze.bounds import BoundsError, check, load_bounds
from analyze.output import printable
from analyze.recordings import RecordingError, load_each

BOUNDS_FILE = pytest.StashKey[Path]()


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("driftlab", "driftlab residual bounds (docs/bounds.md)")
    group.addoption("--driftlab-bounds", metavar="FILE", help="a bounds file: one test per recording and bound")
    group.addoption("--driftlab-recordings", metavar="PATH", action="append",
                    help="recordings, or folders of them, to check against --driftlab-bounds (repeatable)")


def pytest_configure(config: pytest.Config) -> None:
    bounds, recordings = config.getoption("driftlab_bounds"), config.getoption("driftlab_recordings")
    if bounds is None and recordings is None:
        return
    if recordings is None:
        raise pytest.UsageError("--driftlab-bounds needs --driftlab-recordings (the recordings to check)")
    if bounds is None:
        raise pytest.UsageError("--driftlab-recordings needs --driftlab-bounds (the bounds to check them against)")
    path = Path(os.path.abspath(bounds))  # as pytest spells the paths it collects (symlinks kept)
    if not path.is_file():
        raise pytest.UsageError(f"--driftlab-bounds {bounds}: no such file")
    config.stash[BOUNDS_FILE] = path
    if not any(Path(os.path.abspath(arg.split("::")[0])) == path for arg in config.args):
        # collected like a test file (pytest_collect_file), whatever the other arguments; but
        # not when one of them names it or its items (a node id): the whole file would run
        config.args.append(str(path))


def pytest_collect_file(file_path: Path, parent: pytest.Collector) -> pytest.Collector | None:
    if file_path == parent.config.stash.get(BOUNDS_FILE, None):
        return BoundsFile.from_parent(parent, path=file_path)
    return None


def node_name(text: str) -> str:
    """A file name as a node id may hold it: pytest reads a ``[`` as the start of an item's
    parameters wherever it is (``p[1].mcap::bound1-...`` was shown as ``...residuals]``
    under xdist), so brackets become parentheses; control characters are escaped."""
    return printable(text).translate(_BRACKETS)


_BRACKETS = str.maketrans("[]", "()")


class BoundsFile(pytest.File):
    """The bounds file: one child per recording that some bound applies to."""

    def collect(self):
        bounds = load_bounds(self.config.getoption("driftlab_bounds"))  # as given: messages name it so
        unmatched = []
        checks = check(load_each(self.config.getoption("driftlab_recordings")), bounds, unmatched)
        for bound, message in unmatched:
            yield SelectsNothing.from_parent(self, name=f"bound{bound.number}-{bound.label}", message=message)
        per_recording = defaultdict(list)
        for one in checks:
            per_recording[one.path].append(one)
        names = [node_name(path.name) for path in per_recording]
        for path, its_checks in per_recording.items():
            name = node_name(path.name)
            if names.count(name) > 1:  # two folders may hold the same name
                name = node_name(str(path))
            yield RecordingChecks.from_parent(self, name=name, checks=its_checks)

    def repr_failure(self, excinfo):
        if excinfo.errisinstance((BoundsError, RecordingError)):  # bad input: its one line says it all
            return str(excinfo.value)
        return super().repr_failure(excinfo)


class RecordingChecks(pytest.Collector):
    """One recording: one item per bound that applies to it."""

    def __init__(self, *, checks, **kwargs):
        super().__init__(**kwargs)
        self.checks = checks

    def collect(self):
        per_bound = defaultdict(list)
        for one in self.checks:
            per_bound[one.bound].append(one)
        for bound, its_checks in per_bound.items():
            yield BoundItem.from_parent(self, name=f"bound{bound.number}-{bound.label}", checks=its_checks)


class BoundExceeded(AssertionError):
    """A run that did not keep its bound; the message lists each limit exceeded."""


class SelectsNothing(pytest.Item):
    """A bound that selects no recording (a typo in its model, say): a failure, not a silent pass."""

    def __init__(self, *, message, **kwargs):
        super().__init__(**kwargs)
        self.message = message

    def runtest(self) -> None:
        raise BoundExceeded(self.message)

    def repr_failure(self, excinfo, style=None):
        return str(excinfo.value)

    def reportinfo(self):
        return self.path, None, self.message


class BoundItem(pytest.Item):
    """One bound on one recording: it passes when every limit of the bound holds."""

    def __init__(self, *, checks, **kwargs):
        super().__init__(**kwargs)
        self.checks = checks

    def runtest(self) -> None:
        exceeded = [one.describe() for one in self.checks if not one.holds]
        if exceeded:
            raise BoundExceeded("\n".join(exceeded))

    def repr_failure(self, excinfo, style=None):
        if excinfo.errisinstance(BoundExceeded):
            return str(excinfo.value)
        return super().repr_failure(excinfo, style)

    def reportinfo(self):
        return self.path, None, f"{self.parent.name}: {self.checks[0].bound.where}"
