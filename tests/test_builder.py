"""The model builder: the generated pendulum and vehicle equal the functions written by hand
(tests/reference/handwritten.py) to round-off, the derived vehicle gamma carries the sign
the source misprinted, the batch variants equal the scalar ones, the descriptions are
equivalent to the hand-written ones, and the cache works without sympy."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from analyze import expressions
from simulate.errors import UsageError
from simulate.models import BUILT_IN, MODELS, loader
from tests.reference.handwritten import PENDULUM_DESCRIPTION, VEHICLE_DESCRIPTION, Pendulum, Vehicle

ROOT = Path(__file__).resolve().parents[1]
HANDWRITTEN = {"pendulum": Pendulum, "vehicle": Vehicle}
DESCRIPTIONS = {"pendulum": PENDULUM_DESCRIPTION, "vehicle": VEHICLE_DESCRIPTION}
CONTRACT = ("mass_matrix", "forces", "constraint_matrix", "gamma", "physical_reactions", "residual_values",
            "residual_scales", "extra_values")
SAMPLES = 50
EXAMPLE_TEXT = (ROOT / "examples/spherical_pendulum.py").read_text()


def random_samples(model, seed: int):
    """Random states (off the constraints: the functions must agree everywhere), times,
    multipliers and parameters around the defaults."""
    rng = np.random.default_rng(seed)
    n, k = len(model.coordinates), len(model.reactions)
    for _ in range(SAMPLES):
        p = tuple(prm.default * rng.uniform(0.5, 2.0) if prm.positive else prm.default + rng.normal()
                  for prm in model.parameters)
        yield rng.uniform(0, 100), rng.normal(size=n) * 3, rng.normal(size=n) * 3, rng.normal(size=k), p


def call(model, name, t, q, v, lam, p):
    fn = getattr(model, name)
    arguments = {"mass_matrix": (q, p), "phi": (q, p), "constraint_matrix": (t, q, p), "residual_scales": (q, v, p),
                 "physical_reactions": (t, q, v, lam, p)}.get(name, (t, q, v, p))
    return np.asarray(fn(*arguments), dtype=float)


def assert_round_off(generated, truth, where):
    scale = max(1.0, float(np.max(np.abs(truth), initial=0.0)))
    np.testing.assert_allclose(generated, truth, rtol=0, atol=1e-13 * scale, err_msg=where)


@pytest.mark.parametrize("name", ["pendulum", "vehicle"])
def test_generated_functions_equal_the_handwritten_ones(name):
    model, truth = MODELS[name], HANDWRITTEN[name]
    functions = CONTRACT + (("phi",) if name == "pendulum" else ())
    assert (model.phi is None) == (name == "vehicle")
    for t, q, v, lam, p in random_samples(model, seed=1):
        for function in functions:
            generated = call(model, function, t, q, v, lam, p)
            expected = call(truth, function, t, q, v, lam, p)
            assert generated.shape == expected.shape, function
            assert_round_off(generated, expected, f"{name}.{function} at t={t}, q={q}, v={v}")
        for got, expected in zip(model.initial_state(p), truth.initial_state(p)):
            assert_round_off(got, expected, f"{name}.initial_state")


def test_the_derived_vehicle_gamma_has_the_sign_the_source_misprinted():
    """gamma_front = (...)(omega + alpha') - (L/2) sin(alpha) omega alpha': the source printed +."""
    model = MODELS["vehicle"]
    p = model.parameter_vector({})
    t, q, v = 0.3, np.array([0.5, -0.2, 0.7]), np.array([1.2, -0.4, 0.9])
    alpha, alpha_rate, _ = Vehicle.driver(t, p)
    front = q[2] + alpha
    common = (-np.cos(front) * v[0] + np.sin(front) * v[1]) * (v[2] + alpha_rate)
    last_term = 0.5 * p[0] * np.sin(alpha) * v[2] * alpha_rate
    assert abs(last_term) > 1e-3  # the two signs differ measurably here
    generated = model.gamma(t, q, v, p)[1]
    assert generated == pytest.approx(common - last_term, abs=1e-14)
    assert abs(generated - (common + last_term)) > 1e-3


@pytest.mark.parametrize("name", ["pendulum", "vehicle"])
def test_gamma_is_minus_the_time_derivative_of_G_along_the_motion(name):
    """gamma = -(dG/dt) v, dG/dt by central differences of G along (t, q + v t): a second
    derivation, numerical, of what the builder differentiates symbolically."""
    model = MODELS[name]
    h = 1e-5
    for t, q, v, _, p in random_samples(model, seed=2):
        G_rate = (model.constraint_matrix(t + h, q + h * v, p) - model.constraint_matrix(t - h, q - h * v, p)) / (2 * h)
        np.testing.assert_allclose(model.gamma(t, q, v, p), -G_rate @ v, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("name", ["pendulum", "vehicle"])
def test_batch_variants_equal_the_scalar_ones(name):
    model = MODELS[name]
    samples = list(random_samples(model, seed=3))
    p = samples[0][4]
    t, Q, V, LAM = (np.array([s[i] for s in samples]) for i in range(4))
    batch = model.batch
    expected = {
        "mass_matrix": [model.mass_matrix(q, p) for q in Q],
        "forces": [model.forces(ti, q, v, p) for ti, q, v in zip(t, Q, V)],
        "constraint_matrix": [model.constraint_matrix(ti, q, p) for ti, q in zip(t, Q)],
        "gamma": [model.gamma(ti, q, v, p) for ti, q, v in zip(t, Q, V)],
        "physical_reactions": [model.physical_reactions(ti, q, v, lam, p) for ti, q, v, lam in zip(t, Q, V, LAM)],
        "residual_values": [model.residual_values(ti, q, v, p) for ti, q, v in zip(t, Q, V)],
        "extra_values": [model.extra_values(ti, q, v, p) for ti, q, v in zip(t, Q, V)],
    }
    got = {
        "mass_matrix": batch.mass_matrix(Q, p), "forces": batch.forces(t, Q, V, p),
        "constraint_matrix": batch.constraint_matrix(t, Q, p), "gamma": batch.gamma(t, Q, V, p),
        "physical_reactions": batch.physical_reactions(t, Q, V, LAM, p),
        "residual_values": batch.residual_values(t, Q, V, p), "extra_values": batch.extra_values(t, Q, V, p),
    }
    for function, rows in expected.items():
        np.testing.assert_allclose(got[function], np.array(rows), rtol=1e-14, atol=1e-14, err_msg=function)


# -- the description -----------------------------------------------------------------------------


def random_columns(model, description, seed: int) -> dict[str, np.ndarray]:
    """Every recorded field (and the parameters) as random columns: formulas that agree on
    these agree as functions."""
    rng = np.random.default_rng(seed)
    names = ["t", *model.fields[1:]]
    columns = {name: rng.normal(size=SAMPLES) * 2 for name in names}
    columns |= {p["name"]: p["default"] * rng.uniform(0.5, 2.0) for p in description["parameters"]}
    return columns


def assert_same_values(ours: str, theirs: str, columns, where: str):
    np.testing.assert_allclose(expressions.evaluate(ours, columns, SAMPLES), expressions.evaluate(theirs, columns, SAMPLES),
                               rtol=1e-13, atol=1e-13, err_msg=f"{where}: {ours!r} vs {theirs!r}")


@pytest.mark.parametrize("name", ["pendulum", "vehicle"])
def test_generated_description_is_equivalent_to_the_handwritten_one(name):
    model, ours, theirs = MODELS[name], MODELS[name].description, DESCRIPTIONS[name]
    for key in ("schema", "name", "summary", "coordinates", "velocities", "units"):
        assert ours[key] == theirs[key], key
    assert [(p["name"], p["default"], p.get("unit"), p.get("positive")) for p in ours["parameters"]] == \
        [(p["name"], p["default"], p.get("unit"), p.get("positive")) for p in theirs["parameters"]]
    assert ours["reactions"] == theirs["reactions"]
    columns = random_columns(model, theirs, seed=4)
    for kind in ("residuals", "extras"):
        assert [c["name"] for c in ours[kind]] == [c["name"] for c in theirs[kind]]
        for a, b in zip(ours[kind], theirs[kind]):
            assert {k: v for k, v in a.items() if k not in ("expression", "scale")} == \
                {k: v for k, v in b.items() if k not in ("expression", "scale")}
            for formula in ("expression", "scale") if kind == "residuals" else ("expression",):
                assert_same_values(a[formula], b[formula], columns, f"{a['name']} {formula}")
    geometry, truth = ours["geometry"], theirs["geometry"]
    for key in ("y_down", "links", "bodies", "trails"):
        assert geometry[key] == truth[key], key
    assert_same_values(geometry["size"], truth["size"], columns, "size")
    assert geometry["points"].keys() == truth["points"].keys()
    for point, xy in geometry["points"].items():
        for ours_, theirs_ in zip(xy, truth["points"][point]):
            assert_same_values(ours_, theirs_, columns, f"point {point}")
    assert [(a["name"], a["at"]) for a in geometry["arrows"]] == [(a["name"], a["at"]) for a in truth["arrows"]]
    for a, b in zip(geometry["arrows"], truth["arrows"]):
        for ours_, theirs_ in zip(a["vector"], b["vector"]):
            assert_same_values(ours_, theirs_, columns, f"arrow {a['name']}")


@pytest.mark.parametrize("name", ["pendulum", "vehicle"])
def test_recorded_residuals_and_extras_match_their_formulas(name):
    """The generated functions and the generated formulas are two printings of one
    declaration: they agree at random states."""
    model = MODELS[name]
    columns = random_columns(model, model.description, seed=5)
    p = tuple(columns[prm.name] for prm in model.parameters)
    n = len(model.coordinates)
    for i in range(SAMPLES):
        t = columns["t"][i]
        q = np.array([columns[c][i] for c in model.coordinates])
        v = np.array([columns[c][i] for c in model.velocities])
        values = model.residual_values(t, q, v, p).tolist() + model.extra_values(t, q, v, p).tolist()
        described = model.description["residuals"] + model.description["extras"]
        at_i = {key: (value[i] if np.ndim(value) else value) for key, value in columns.items()}
        formulas = [float(expressions.evaluate(entry["expression"], at_i)) for entry in described]
        np.testing.assert_allclose(values, formulas, rtol=1e-12, atol=1e-12)
        assert n == len(v)


# -- the cache ----------------------------------------------------------------------------------


def run_python(code: str, cache: Path | str) -> subprocess.CompletedProcess:
    env = os.environ | {"DRIFTLAB_CACHE": str(cache), "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300, cwd=ROOT)


def test_a_cached_model_loads_without_sympy(tmp_path):
    declaration = tmp_path / "model.py"
    declaration.write_text(EXAMPLE_TEXT)
    code = f"import sys; from simulate.models import loader; loader.load({str(declaration)!r}); print('sympy' in sys.modules)"
    first = run_python(code, tmp_path / "cache")
    assert first.returncode == 0 and first.stdout.strip() == "True", first.stderr
    assert len(list((tmp_path / "cache/models").glob("model_*.py"))) == 1
    assert not list((tmp_path / "cache/models").glob(".*.tmp"))  # written under a temporary name, then renamed
    second = run_python(code, tmp_path / "cache")
    assert second.returncode == 0 and second.stdout.strip() == "False", second.stderr
    # the built-in models: one module each beside their declarations, never in the cache
    generated = sorted(p.stem.rsplit("_", 1)[0] for p in (ROOT / "simulate/models/__generated__").glob("*.py"))
    assert set(generated) >= {Path(file).stem for file in BUILT_IN}


def test_a_changed_declaration_is_generated_anew(tmp_path, monkeypatch):
    monkeypatch.setenv("DRIFTLAB_CACHE", str(tmp_path / "cache"))
    loader.cache_dir.cache_clear()
    try:
        declaration = tmp_path / "model.py"
        declaration.write_text((ROOT / "simulate/models/pendulum.py").read_text())
        first = loader.load(declaration)
        declaration.write_text(declaration.read_text().replace('"length", 1.0', '"length", 2.0'))
        second = loader.load(declaration)
        assert [p.default for p in first.parameters][0] == 1.0 and [p.default for p in second.parameters][0] == 2.0
        assert len(list((tmp_path / "cache/models").glob("model_*.py"))) == 2
    finally:
        loader.cache_dir.cache_clear()


def test_the_generated_module_is_named_after_its_code(tmp_path, monkeypatch):
    """numba's cache refers to a compiled function's module by name: the same code must get
    the same name wherever it was written and whatever its cache key (which changes with the
    builder's source even when the printed code does not), else a cached kernel would name
    a module that no process defines any more."""
    declaration = tmp_path / "model.py"
    declaration.write_text(EXAMPLE_TEXT)
    modules = []
    try:
        for cache in ("one", "two"):
            monkeypatch.setenv("DRIFTLAB_CACHE", str(tmp_path / cache))
            loader.cache_dir.cache_clear()
            modules.append(loader.load(declaration).mass_matrix.__module__)
    finally:
        loader.cache_dir.cache_clear()
    assert modules[0] == modules[1] and modules[0].startswith("driftlab_model_model_")


def test_an_unwritable_cache_falls_back_to_a_temporary_folder(tmp_path):
    blocked = tmp_path / "a-file"
    blocked.write_text("not a folder")
    result = run_python("from simulate.models import loader, MODELS; print(loader.cache_dir())", blocked / "cache")
    assert result.returncode == 0, result.stderr
    assert Path(result.stdout.strip()).is_relative_to(Path(os.environ.get("TMPDIR", "/tmp")))


# -- declaration mistakes ------------------------------------------------------------------------


SPHERE = EXAMPLE_TEXT
MISTAKES = {
    "a parameter without default": (('"mass", 1.0, "mass"', '"mass", help="mass"'), "parameter 'mass' has no default"),
    "an inconsistent initial state": (("x=l, y=0", "x=l, y=l"), "violates the constraint 'rod': phi = "),
    "a name used twice": (('m.coordinate("y", "vy"', 'm.coordinate("x", "vy"'), "coordinate name 'x' is used twice"),
    "a kinetic energy that is no quadratic form": (("vz**2) / 2", "vz**3) / 2"),
                                                   "kinetic energy: not quadratic in the velocities"),
    "a symbol that is not declared": (("mass * g * z)", 'mass * sp.Symbol("k") * z)'), "potential energy: uses k"),
    "no MODEL": (("MODEL = m", "model = m"), "defines no MODEL"),
    "a syntax error": (("m.run_defaults(", "m.run_defaults(("), "syntax error"),
    "a planar point in a spatial drawing": (('"bob": (x, y, z)', '"bob": (x, z)'),
                                            "draw: point 'bob' needs three formulas (x, y, z), as the first point has"),
    "a planar arrow in a spatial drawing": (("(lam * x, lam * y, lam * z)", "(lam * x, lam * z)"),
                                            "draw: arrow 'tension' needs three formulas (x, y, z)"),
}


@pytest.mark.parametrize("mistake", MISTAKES)
def test_a_declaration_mistake_is_one_line_naming_the_file(tmp_path, monkeypatch, mistake):
    monkeypatch.setenv("DRIFTLAB_CACHE", str(tmp_path / "cache"))
    loader.cache_dir.cache_clear()
    (old, new), message = MISTAKES[mistake]
    assert old in SPHERE
    path = tmp_path / "broken.py"
    path.write_text(SPHERE.replace(old, new))
    try:
        with pytest.raises(UsageError) as error:
            loader.load(path)
    finally:
        loader.cache_dir.cache_clear()
    text = str(error.value)
    assert text.startswith(str(path)) and message in text and "\n" not in text, text
    assert not list((tmp_path / "cache/models").glob("broken_*.py"))  # nothing cached


MIXED = '''
import math
import sympy as sp
from simulate.models.builder import Mechanism

m = Mechanism("ring-skate", "a skate on a ring that turns with time, free to rise")
l = m.parameter("length", 1.5, "ring radius", positive=True)
w = m.parameter("w", 0.7, "turning rate")
x, vx = m.coordinate("x", "vx")
y, vy = m.coordinate("y", "vy")
z, vz = m.coordinate("z", "vz")
m.mass_matrix(sp.eye(3))
m.forces([0, 0, -1])
m.nonholonomic("blade", [sp.sin(w * m.t) * z, -sp.cos(w * m.t), y], reaction="side")
m.holonomic("ring", (x**2 + y**2 - l**2) / 2, reaction="hoop")
# on the ring at 0.5 rad, rising at 1: the blade and the ring fix vx and vy
_x, _y = 1.5 * math.cos(0.5), 1.5 * math.sin(0.5)
m.initial_state(x=_x, y=_y, vx=-_y * _y / _x, vy=_y, vz=1)
m.draw(points={"o": (0, 0), "skate": (x, y)})
MODEL = m
'''


def test_a_model_with_both_kinds_of_constraint(tmp_path, monkeypatch):
    """Holonomic rows come first in G (and the reactions in that order) whatever the order of
    declaration, phi has only those rows, and gamma includes the blade's explicit time
    dependence."""
    monkeypatch.setenv("DRIFTLAB_CACHE", str(tmp_path / "cache"))
    loader.cache_dir.cache_clear()
    declaration = tmp_path / "mixed.py"
    declaration.write_text(MIXED)
    try:
        model = loader.load(declaration)
    finally:
        loader.cache_dir.cache_clear()
    assert model.reactions == ("hoop", "side")
    assert model.residuals == ("blade_residual", "ring_residual", "ring_velocity_residual")  # as declared
    rng = np.random.default_rng(6)
    p = model.parameter_vector({})
    for _ in range(SAMPLES):
        t, q, v = rng.uniform(0, 10), rng.normal(size=3), rng.normal(size=3)
        x, y, z = q
        np.testing.assert_allclose(model.phi(q, p), [(x * x + y * y - p[0] ** 2) / 2], atol=1e-14)
        expected_G = [[x, y, 0.0], [np.sin(p[1] * t) * z, -np.cos(p[1] * t), y]]
        np.testing.assert_allclose(model.constraint_matrix(t, q, p), expected_G, atol=1e-14)
        h = 1e-5
        G_rate = (model.constraint_matrix(t + h, q + h * v, p) - model.constraint_matrix(t - h, q - h * v, p)) / (2 * h)
        np.testing.assert_allclose(model.gamma(t, q, v, p), -G_rate @ v, rtol=1e-6, atol=1e-6)
        blade, _, ring_velocity = model.residual_values(t, q, v, p)
        np.testing.assert_allclose([ring_velocity, blade], model.constraint_matrix(t, q, p) @ v, atol=1e-14)


def test_the_formulations_use_only_the_holonomic_rows_for_phi(tmp_path, monkeypatch):
    """projection, baumgarte and ggl correct phi on its own rows of G and keep both kinds of
    constraint on a skate that moves along its ring."""
    from simulate.run import Run, simulate

    monkeypatch.setenv("DRIFTLAB_CACHE", str(tmp_path / "cache"))
    loader.cache_dir.cache_clear()
    declaration = tmp_path / "mixed.py"
    declaration.write_text(MIXED)
    try:
        for formulation in ("projection", "baumgarte", "ggl"):
            run = simulate(Run(model=str(declaration), formulation=formulation, rtol=1e-9, atol=1e-12, duration=3.0))
            assert run.status == "ok", run.reason
            assert np.ptp(run.column("x")) > 0.5, "the skate should move along the ring"
            bound = 1e-12 if formulation == "projection" else 1e-8
            for name in ("blade_residual", "ring_residual", "ring_velocity_residual"):
                assert np.max(np.abs(run.column(name))) < bound, (formulation, name)
    finally:
        loader.cache_dir.cache_clear()


def test_coordinates_in_declares_as_coordinate_does():
    """``coordinates_in(unit, pairs...)`` is ``coordinate`` for each pair: the same symbols,
    order and units (the velocities' per second unless velocity_unit says otherwise)."""
    from simulate.models.builder import Mechanism

    one, several = Mechanism("a", "one by one"), Mechanism("b", "at once")
    one.coordinate("x", "vx", unit="m")
    one.coordinate("y", "vy", unit="m")
    one.coordinate("yaw", "yaw_rate", unit="rad", velocity_unit="rad/s")
    pairs = several.coordinates_in("m", ("x", "vx"), ("y", "vy"))
    several.coordinates_in("rad", ("yaw", "yaw_rate"), velocity_unit="rad/s")
    assert [str(symbol) for pair in pairs for symbol in pair] == ["x", "vx", "y", "vy"]
    assert (several.coordinates, several.velocities, several.units) == (one.coordinates, one.velocities, one.units)
    with pytest.raises(UsageError):
        several.coordinates_in("m", ("x", "vz"))  # a name declared twice is refused as by coordinate
