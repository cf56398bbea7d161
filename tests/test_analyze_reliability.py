"""``analyze`` against crafted recordings (issue 13, items 2, 11, 14 and 19): metadata that
tries to inject Markdown or HTML into the report, NaN samples, odd or impossible metadata,
and one bad file among good ones. The recordings are written with the plain ``mcap`` writer
(tests/test_any_model.py's dumbbell), as another tool would write them."""

import json

import numpy as np
import pytest
from test_any_model import FIELDS, RUN, dumbbell, write

from analyze.cli import EXIT_SOME_UNREADABLE

INJECTION = "\n# INJECTED\n<img src=x onerror=alert(1)>"
T = np.linspace(0.0, 4.0, 401)


def assert_one_line_error(result, *named):
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    for text in named:
        assert text in lines[0], lines[0]


def assert_no_traceback(result):
    assert "Traceback" not in result.stderr, result.stderr


# -- item 2: nothing a recording says becomes Markdown or HTML in the report -------------------------------------

def test_injected_metadata_stays_text_in_the_markdown_report(tmp_path, cli):
    failed = RUN | {"status": "failed", "reason": f"step size underflow{INJECTION}",
                    "diagnosis": INJECTION, "method": f"BDF{INJECTION}", "option.omega": INJECTION}
    write(tmp_path / "failed.mcap", dumbbell(T, 1e-6), run=failed)
    write(tmp_path / "odd.mcap", dumbbell(T, 0.0), run=RUN | {"formulation": f"exact{INJECTION}"})
    result = cli("analyze", "report", str(tmp_path), "--out", str(tmp_path / "report"))
    assert result.returncode == 0, result.stderr
    markdown = (tmp_path / "report" / "report.md").read_text()
    assert "INJECTED" in markdown  # the text is there, as text
    assert not [line for line in markdown.splitlines() if line.lstrip().startswith("# INJECTED")]
    assert "<img" not in markdown
    assert "step size underflow" in markdown
    # the HTML report shows the same text, escaped once (no Markdown escapes left in it)
    page = (tmp_path / "report" / "report.html").read_text()
    assert "<img src=x" not in page and "&lt;img src=x onerror=alert(1)&gt;" in page
    assert "\\#" not in page and "&amp;lt;" not in page


# -- item 11: NaN samples ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("column, rows", [("x1", slice(0, 1)), ("x1", slice(200, None)), ("x1", slice(None, None, 2)),
                                         ("t", slice(200, None))])
def test_a_report_on_nan_samples_is_written(tmp_path, cli, column, rows):
    columns = dumbbell(T.copy(), 1e-6)  # its "t" is the array given: T stays as it is
    columns[column][rows] = np.nan
    write(tmp_path / "nan.mcap", columns, run=RUN)
    result = cli("analyze", "report", str(tmp_path / "nan.mcap"), "--out", str(tmp_path / "report"))
    assert_no_traceback(result)
    assert result.returncode == 0, result.stderr
    (entry,) = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert entry["samples"] == T.size
    if column == "x1":  # a NaN position makes the rod's residual NaN: no maximum to report
        assert entry["residuals"]["rod_residual"]["max"] is None
        assert entry["recorded_residuals_agree"] is False  # the recorded channel is finite there


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_a_summary_of_all_nan_samples_is_shown(tmp_path, cli):
    columns = {name: np.full_like(T, np.nan) if name != "t" else T for name in FIELDS}
    write(tmp_path / "nan.mcap", columns, run=RUN)
    result = cli("analyze", "summary", str(tmp_path / "nan.mcap"), "--json")
    assert_no_traceback(result)
    assert result.returncode == 0, result.stderr
    (entry,) = json.loads(result.stdout)
    assert entry["residuals"]["rod_residual"]["max"] is None
    result = cli("analyze", "report", str(tmp_path / "nan.mcap"), "--out", str(tmp_path / "report"))
    assert_no_traceback(result)
    assert result.returncode == 0, result.stderr


# -- item 14: crafted metadata -----------------------------------------------------------------------------------

@pytest.mark.parametrize("value", ["-1", "0", "nan", "inf"])
def test_a_parameter_outside_what_its_description_allows_is_named(tmp_path, cli, value):
    path = write(tmp_path / "negative.mcap", dumbbell(T, 0.0), run=RUN,
                 parameters={"parameter.L": value, "parameter.m": "0.5"})
    for command in (["summary"], ["report", "--out", str(tmp_path / "report")]):
        result = cli("analyze", command[0], str(path), *command[1:])
        assert_one_line_error(result, str(path), "parameter.L", value)
    assert not (tmp_path / "report").exists()


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_negative_times_are_analysed_where_they_can_be(tmp_path, cli):
    columns = dumbbell(T, 1e-6)
    columns["t"] = T - 2.0  # a run from t = -2 to 2: odd, not wrong
    write(tmp_path / "negative_t.mcap", columns, run=RUN)
    result = cli("analyze", "report", str(tmp_path), "--out", str(tmp_path / "report"))
    assert_no_traceback(result)
    assert result.returncode == 0, result.stderr
    (entry,) = json.loads((tmp_path / "report" / "summary.json").read_text())
    half = 0.5 * 2.0 * (1 + 1e-6 * T**2)
    assert entry["residuals"]["rod_residual"]["max"] == pytest.approx(np.max((2 * half) ** 2 - 4.0), rel=1e-6)


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_times_that_go_backwards_are_analysed_or_named(tmp_path, cli):
    columns = dumbbell(T, 1e-6)
    columns["t"] = T[::-1].copy()
    write(tmp_path / "backwards.mcap", columns, run=RUN)
    for command in (["summary"], ["report", "--out", str(tmp_path / "report")]):
        result = cli("analyze", command[0], str(tmp_path / "backwards.mcap"), *command[1:])
        assert_no_traceback(result)
        assert result.returncode in (0, 2), result.stderr
        if result.returncode == 2:
            assert_one_line_error(result, "backwards.mcap")


def test_a_missing_column_is_named(tmp_path, cli):
    fields = [f for f in FIELDS if f != "u2"]
    path = write(tmp_path / "missing.mcap", dumbbell(T, 0.0), fields=fields, run=RUN)
    result = cli("analyze", "summary", str(path))
    assert_one_line_error(result, str(path), "u2")


@pytest.mark.parametrize("key, value", [("duration", "-4"), ("rtol", "-1e-6"), ("sample_dt", "nan"),
                                        ("rtol", "x"), ("stats.nfev", "-3")])
def test_odd_run_metadata_gives_a_report_or_a_named_field(tmp_path, cli, key, value):
    path = write(tmp_path / "odd.mcap", dumbbell(T, 1e-6), run=RUN | {key: value})
    result = cli("analyze", "report", str(path), "--out", str(tmp_path / "report"))
    assert_no_traceback(result)
    if result.returncode == 2:
        assert_one_line_error(result, str(path), key)
        return
    assert result.returncode == 0, result.stderr
    (entry,) = json.loads((tmp_path / "report" / "summary.json").read_text())
    half = 0.5 * 2.0 * (1 + 1e-6 * T**2)  # the samples are not odd: their residual is the closed form's
    assert entry["residuals"]["rod_residual"]["max"] == pytest.approx(np.max((2 * half) ** 2 - 4.0), rel=1e-6)


# -- item 19: one bad file among good ones -----------------------------------------------------------------------

@pytest.fixture
def mixed(tmp_path):
    """Two good recordings and two bad files in one folder."""
    folder = tmp_path / "runs"
    folder.mkdir()
    write(folder / "a_good.mcap", dumbbell(T, 1e-6), run=RUN | {"formulation": "stretching"})
    write(folder / "c_good.mcap", dumbbell(T, 0.0), run=RUN)
    (folder / "b_garbage.mcap").write_bytes(b"not a recording at all")
    write(folder / "d_missing.mcap", dumbbell(T, 0.0), fields=[f for f in FIELDS if f != "u2"], run=RUN)
    return folder


def assert_bad_files_named(result, folder):
    assert_no_traceback(result)
    assert result.returncode == EXIT_SOME_UNREADABLE, result.stderr
    lines = result.stderr.strip().splitlines()
    bad = [line for line in lines if ".mcap" in line]
    assert len(bad) == 2, result.stderr
    assert str(folder / "b_garbage.mcap") in bad[0] and "not an MCAP file" in bad[0]
    assert str(folder / "d_missing.mcap") in bad[1] and "u2" in bad[1]


def test_summary_shows_the_good_runs_and_names_each_bad_file(mixed, cli):
    result = cli("analyze", "summary", str(mixed), "--json")
    assert_bad_files_named(result, mixed)
    assert [e["file"] for e in json.loads(result.stdout)] == ["a_good.mcap", "c_good.mcap"]


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_report_covers_the_good_runs_and_names_each_bad_file(mixed, tmp_path, cli):
    result = cli("analyze", "report", str(mixed), "--out", str(tmp_path / "report"))
    assert_bad_files_named(result, mixed)
    entries = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert [e["file"] for e in entries] == ["a_good.mcap", "c_good.mcap"]
    markdown = (tmp_path / "report" / "report.md").read_text()
    assert "b_garbage.mcap" in markdown and "d_missing.mcap" in markdown  # the report says what it left out


def test_replay_writes_the_good_runs_and_names_each_bad_file(mixed, tmp_path, cli):
    result = cli("analyze", "replay", str(mixed), "--rrd", str(tmp_path / "out.rrd"))
    assert_bad_files_named(result, mixed)
    assert "2 run(s)" in result.stdout
    assert (tmp_path / "out.rrd").stat().st_size > 0


@pytest.mark.slow  # several seconds (fresh processes): the full suite's, not the quick subset's
def test_only_bad_files_is_still_exit_2(tmp_path, cli):
    (tmp_path / "garbage.mcap").write_bytes(b"not a recording at all")
    for command in (["summary"], ["report", "--out", str(tmp_path / "report")],
                    ["replay", "--rrd", str(tmp_path / "out.rrd")]):
        result = cli("analyze", command[0], str(tmp_path), *command[1:])
        assert_no_traceback(result)
        assert result.returncode == 2, result.stderr
        assert str(tmp_path / "garbage.mcap") in result.stderr
    assert not (tmp_path / "report").exists() and not (tmp_path / "out.rrd").exists()
