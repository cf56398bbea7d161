"""Declare a constrained mechanism with sympy; the builder derives the rest.

A declaration file (``docs/models.md``) builds a ``Mechanism`` and names it ``MODEL``::

    m = Mechanism("pendulum", "mass on a cable")
    length = m.parameter("length", 1.0, "cable length", unit="m", positive=True)
    x, vx = m.coordinate("x", "vx", unit="m")
    ...
    lam = m.holonomic("cable", (x**2 + y**2 - length**2) / 2, reaction="R")
    MODEL = m

From it the builder derives ``G = dphi/dq`` (holonomic rows first, then the velocity
constraints' rows) and ``gamma = -(dG/dt) v``, where ``dG/dt = sum_j dG/dq_j v_j + dG/dt``
includes the explicit time dependence (the car's steering), and prints the source of a
Python module: the scalar functions of the ``Model`` contract (``simulate/models/base.py``:
``math`` and nested-tuple arrays, so numba compiles them unchanged), their batch variants
(numpy over N samples) and the model description (``docs/model-description.md``). That
module is what ``simulate.models.loader`` caches and imports: sympy runs once per version
of a declaration file, never in the hot path.

Mistakes in a declaration raise ``UsageError`` with a one-line message; the loader prefixes
the file and line.
"""

from __future__ import annotations

import builtins
import keyword
import math
import pprint
import random
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import sympy as sp
from sympy.printing.numpy import NumPyPrinter
from sympy.printing.precedence import precedence
from sympy.printing.pycode import PythonCodePrinter

from analyze.text import progress_bar
from simulate.errors import UsageError

DESCRIPTION_SCHEMA = "driftlab.model/1"
MODEL_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]*\Z")
# names a declaration may not use: the generated code's modules, the builtins it calls, and the
# functions and constants of the description's formulas (analyze/expressions.py)
FORMULA_NAMES = {"sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh", "exp", "log",
                 "sqrt", "abs", "Abs", "hypot", "sign", "min", "max", "pi", "E"}
RESERVED = frozenset({"t", "math", "numpy", "functools"} | FORMULA_NAMES | set(dir(builtins)))
LEVELS = ("position", "velocity")


class _ScalarPrinter(PythonCodePrinter):
    """sympy's Python printer, with small integer powers written as products: ``x**2``
    is libm's ``pow`` in Python, which may differ from ``x*x`` in the last bit, and
    ``x*x`` under numba. Written out, the Python and the compiled model functions compute
    the same products and agree bit for bit (which the backends' identical steps need,
    docs/compiled.md)."""

    def _print_Pow(self, expr, rational=False):
        base, exponent = expr.as_base_exp()
        if exponent.is_Integer and 2 <= abs(int(exponent)) <= 4:
            factor = self.parenthesize(base, precedence(expr), strict=False)
            product = "*".join([factor] * abs(int(exponent)))
            return f"({product})" if exponent > 0 else f"(1/({product}))"
        return super()._print_Pow(expr, rational=rational)


SCALAR_PRINTER = _ScalarPrinter({"fully_qualified_modules": True, "standard": "python3"})  # math.sin(x)
BATCH_PRINTER = NumPyPrinter()  # numpy.sin(x)


@dataclass
class _Constraint:
    name: str
    kind: str  # "holonomic" (phi) or "nonholonomic" (a row of G)
    expression: sp.Expr | list  # phi, or the row
    multiplier: sp.Symbol
    reaction: str


@dataclass
class _Reaction:
    name: str
    symbol: sp.Symbol
    expression: sp.Expr
    help: str = ""
    unit: str | None = None
    one_sided: str | None = None


@dataclass
class _Channel:  # a recorded residual or extra
    name: str
    expression: sp.Expr
    unit: str | None = None
    scale: sp.Expr = sp.Integer(1)  # residuals only
    level: str = ""  # residuals only
    conserved: bool = False  # extras only


@dataclass
class _Parameter:
    name: str
    default: float
    help: str
    unit: str | None
    positive: bool
    limit: float
    below: float


@dataclass
class _Drawing:
    points: dict[str, tuple]
    links: list[tuple[str, str, str]]
    bodies: list[str]
    arrows: dict[str, tuple]
    trails: list[str]
    size: sp.Expr
    y_down: bool


class Mechanism:
    """The declaration of a model: coordinates, parameters, dynamics, constraints, what is
    recorded and how it is drawn. Every method checks what it is given at once, so that a
    mistake is reported at the line that makes it."""

    def __init__(self, name: str, summary: str, *, mechanism: str | None = None):
        """``mechanism``: the name runs of this mechanism share whatever simulated or described
        them (a MuJoCo model of it, another declaration): the report puts them in one section."""
        if not isinstance(name, str) or not MODEL_NAME.match(name):
            raise UsageError(f"model name {name!r}: must be letters, digits, '-' or '_', starting with a letter")
        if mechanism is not None and (not isinstance(mechanism, str) or not MODEL_NAME.match(mechanism)):
            raise UsageError(f"mechanism {mechanism!r}: must be letters, digits, '-' or '_', starting with a letter")
        self.name, self.summary, self.mechanism = name, str(summary), mechanism
        self.t = sp.Symbol("t", real=True)
        self.parameters: list[_Parameter] = []
        self.coordinates: list[sp.Symbol] = []
        self.velocities: list[sp.Symbol] = []
        self.units: dict[str, str] = {}
        self.constraints: list[_Constraint] = []
        self.reactions: dict[str, _Reaction] = {}
        self.residuals: list[_Channel] = []
        self.extras: list[_Channel] = []
        self.drawing: _Drawing | None = None
        self.references: list[dict] = []  # the description's "references": closed forms to compare with
        self.rtol, self.atol, self.duration = 1e-6, 1e-9, 10.0
        self._mass_matrix: sp.Matrix | None = None
        self._forces: sp.Matrix | None = None
        # the declaration by energies (Lagrange's equations): sums of what each call adds
        self._kinetic: sp.Expr | None = None
        self._potential: sp.Expr = sp.Integer(0)
        self._generalized: sp.Matrix | None = None
        self._initial: dict[str, sp.Expr] = {}
        self._names: set[str] = set()
        self._symbols: dict[str, sp.Symbol] = {}  # parameters and state, by name
        self._extra_definitions: dict[sp.Symbol, sp.Expr] = {}

    # ------------------------------------------------------------ declarations

    def parameter(self, name: str, default: float | None = None, help: str = "", *, unit: str | None = None,
                  positive: bool = False, limit: float = 1e6, below: float = math.inf) -> sp.Symbol:
        """A parameter of the model (a ``--<name>`` option); returns its symbol. Values must be
        finite, > 0 if ``positive``, at most ``limit`` in size and below ``below``."""
        self._claim(name, "parameter")
        if default is None:
            raise UsageError(f"parameter {name!r} has no default")
        try:
            default = float(default)
        except (TypeError, ValueError):
            raise UsageError(f"parameter {name!r}: default must be a number, got {default!r}") from None
        if positive and not default > 0:
            raise UsageError(f"parameter {name!r} is positive, but its default is {default!r}")
        if not default < below:
            raise UsageError(f"parameter {name!r} must be below {below!r}, but its default is {default!r}")
        self.parameters.append(_Parameter(name, default, str(help), unit, bool(positive), float(limit), float(below)))
        symbol = sp.Symbol(name, positive=True) if positive else sp.Symbol(name, real=True)
        self._symbols[name] = symbol
        return symbol

    def coordinate(self, name: str, velocity: str, *, unit: str | None = None,
                   velocity_unit: str | None = None) -> tuple[sp.Symbol, sp.Symbol]:
        """A coordinate and the name of its velocity; returns both symbols. The velocity's
        unit is the coordinate's per second unless given."""
        self._claim(name, "coordinate")
        self._claim(velocity, "velocity")
        q, v = sp.Symbol(name, real=True), sp.Symbol(velocity, real=True)
        self.coordinates.append(q)
        self.velocities.append(v)
        self._symbols |= {name: q, velocity: v}
        if unit:
            self.units[name] = unit
        if velocity_unit or unit:
            self.units[velocity] = velocity_unit or f"{unit}/s"
        return q, v

    def coordinates_in(self, unit: str, *pairs: tuple[str, str],
                       velocity_unit: str | None = None) -> list[tuple[sp.Symbol, sp.Symbol]]:
        """Several coordinates of one unit: ``coordinate`` for each (name, velocity) pair in
        order; returns their (coordinate, velocity) symbols."""
        return [self.coordinate(name, velocity, unit=unit, velocity_unit=velocity_unit) for name, velocity in pairs]

    def mass_matrix(self, matrix) -> None:
        """``M(q)``, n x n and symmetric; may be singular (massless parts)."""
        self._one_form("mass_matrix")
        matrix = sp.Matrix(matrix)
        self._check_symbols("mass matrix", list(matrix), self._parameter_symbols() | set(self.coordinates))
        if (matrix - matrix.T).applyfunc(sp.expand) != sp.zeros(*matrix.shape):
            raise UsageError("mass matrix: not symmetric")
        self._mass_matrix = matrix

    def forces(self, vector) -> None:
        """The applied forces ``f(t, q, v)``, one per coordinate."""
        self._one_form("forces")
        vector = sp.Matrix(self._expand_extras(list(vector)))
        self._check_symbols("forces", list(vector), self._state_symbols(time=True))
        self._forces = vector

    def kinetic_energy(self, T) -> None:
        """Adds ``T(q, v)``, a quadratic form in the velocities, to the kinetic energy: the
        declaration by energies, from which ``derive`` writes ``M(q)`` and ``f`` by Lagrange's
        equations (instead of ``mass_matrix`` and ``forces``)."""
        self._one_form("energies")
        T = sp.sympify(self._expand_extras([T])[0])
        self._check_symbols("kinetic energy", [T], self._parameter_symbols() | set(self.coordinates) | set(self.velocities))
        _check_quadratic_form(T, self.velocities)
        self._kinetic = T if self._kinetic is None else self._kinetic + T

    def potential_energy(self, V) -> None:
        """Adds ``V(t, q)`` to the potential energy (its forces are ``-dV/dq``)."""
        self._one_form("energies")
        V = sp.sympify(self._expand_extras([V])[0])
        self._check_symbols("potential energy", [V], self._parameter_symbols() | set(self.coordinates) | {self.t})
        self._potential += V

    def generalized_forces(self, vector) -> None:
        """Adds the generalized non-conservative forces ``Q(t, q, v)`` (dampers, drives; one
        per coordinate: the work ``Q . dq`` they do) to the declaration by energies."""
        self._one_form("energies")
        vector = sp.Matrix(self._expand_extras(list(vector)))
        if len(vector) != len(self.coordinates):
            raise UsageError(f"generalized forces: {len(vector)} entries, must be {len(self.coordinates)} "
                             f"(one per coordinate)")
        self._check_symbols("generalized forces", list(vector), self._state_symbols(time=True))
        self._generalized = vector if self._generalized is None else self._generalized + vector

    def _one_form(self, call: str) -> None:
        """The Newton form (``mass_matrix``, ``forces``) and the energies are two ways of
        saying the same thing: a declaration says it once."""
        newton = self._mass_matrix is not None or self._forces is not None
        energies = self._kinetic is not None or self._generalized is not None or self._potential != 0
        if (call == "energies" and newton) or (call != "energies" and energies):
            raise UsageError(f"{call if call != 'energies' else 'the energies'}: the model is already declared "
                             f"{'by mass_matrix/forces' if newton else 'by its energies'}; use one form, not both")

    def rigid_body(self, name: str, mass, inertia, *, position=(0, 0, 0), centre=(0, 0, 0),
                   orientation="euler-parameters", axes: str = "zxz", gravity=None, spare_inertia=None) -> RigidBody:
        """A rigid body in space; adds its kinetic energy (and potential energy in ``gravity``,
        a vector of three formulas) to the declaration by energies and returns it
        (``RigidBody``: its rotation, points and point velocities, for the constraints and the
        drawing).

        ``position``: three formulas of the coordinates, where the body's frame has its origin;
        ``centre``: its centre of mass in that frame; ``inertia``: the inertia tensor about
        the centre of mass in the body's axes (three principal moments or a 3x3 matrix).
        ``orientation``: ``"euler-parameters"`` declares four coordinates ``<name>_e0..e3``
        (a unit quaternion) and the holonomic constraint ``<name>_quaternion_norm``,
        ``|e|^2 - 1 = 0``, whose residual is recorded; or three angle coordinates (already
        declared), turning in turn about the body's axes ``axes`` (``"zxz"``: precession,
        nutation, spin; ``"zxy"``, ...).

        In Euler parameters ``T = w^T J w / 2`` (``w = 2 L(e) e'``, the body's angular velocity)
        does not see ``e . e'``, the rate of the norm, and ``M`` would be singular along ``e``;
        the helper adds ``spare_inertia (2 e . e')^2 / 2`` (default: the mean principal moment),
        which vanishes on the velocity constraint and changes only the norm's multiplier
        (Betsch & Siebert 2009), so that ``M`` is invertible (``rattle`` needs ``M^-1``)."""
        self._claim(name, "rigid body")
        mass = sp.sympify(mass)
        J = sp.Matrix(inertia) if not isinstance(inertia, (list, tuple)) or len(inertia) != 3 \
            or isinstance(inertia[0], (list, tuple)) else sp.diag(*inertia)
        if J.shape != (3, 3) or (J - J.T).applyfunc(sp.expand) != sp.zeros(3, 3):
            raise UsageError(f"rigid body {name!r}: inertia must be three principal moments or a symmetric 3x3 matrix")
        params_q = self._parameter_symbols() | set(self.coordinates)
        position, centre = self._triple(name, "position", position), self._triple(name, "centre", centre)
        self._check_symbols(f"rigid body {name!r}", [mass, *J], self._parameter_symbols())
        self._check_symbols(f"rigid body {name!r} centre", list(centre), self._parameter_symbols())
        if orientation == "euler-parameters":
            e = [self.coordinate(f"{name}_e{i}", f"{name}_e{i}_rate")[0] for i in range(4)]
            rates = self.velocities[-4:]
            rotation, w = _quaternion_rotation(e), 2 * _quaternion_L(e) * sp.Matrix(rates)
            # in the world's axes 2 E(e) e': linear in e, as R(e) w (cubic) is only on |e| = 1
            w_world = 2 * _quaternion_E(e) * sp.Matrix(rates)
            self.holonomic(f"{name}_quaternion_norm", sum(c**2 for c in e) - 1,
                           reaction=f"{name}_quaternion_norm_multiplier", scale=1)
            spare = sp.sympify(spare_inertia) if spare_inertia is not None else J.trace() / 3
            extra = spare * (2 * sum(c * r for c, r in zip(e, rates))) ** 2 / 2
        else:
            angles = list(orientation)
            if len(angles) != 3 or any(a not in self.coordinates for a in angles):
                raise UsageError(f"rigid body {name!r}: orientation must be 'euler-parameters' or three angle "
                                 f"coordinates, got {orientation!r}")
            if len(axes) != 3 or set(axes) - set("xyz") or axes[0] == axes[1] or axes[1] == axes[2]:
                raise UsageError(f"rigid body {name!r}: axes must be three of x, y, z, no two in turn the same, "
                                 f"got {axes!r}")
            rates = [self.velocities[self.coordinates.index(a)] for a in angles]
            turns = [_axis_rotation(axis, angle) for axis, angle in zip(axes, angles)]
            rotation = turns[0] * turns[1] * turns[2]
            # w in the body's axes: each rate about its own axis, carried through the turns after it
            w = (turns[1] * turns[2]).T * _unit(axes[0]) * rates[0] + turns[2].T * _unit(axes[1]) * rates[1] \
                + _unit(axes[2]) * rates[2]
            extra, w_world = sp.Integer(0), rotation * w
        self._check_symbols(f"rigid body {name!r} position", list(position), params_q)
        body = RigidBody(self, name, mass, J, position, centre, rotation, w, w_world)
        self.kinetic_energy(body.kinetic_energy + extra)
        if gravity is not None:
            g = self._triple(name, "gravity", gravity)
            body.potential_energy = -mass * g.dot(sp.Matrix(body.point(centre)))
            self.potential_energy(body.potential_energy)
        return body

    def _triple(self, name: str, what: str, xyz) -> sp.Matrix:
        if len(xyz) != 3:
            raise UsageError(f"rigid body {name!r}: {what} needs three formulas (x, y, z), got {len(xyz)}")
        return sp.Matrix([sp.sympify(c) for c in self._expand_extras(list(xyz))])

    def holonomic(self, name: str, phi, *, reaction: str | None = None, scale=1, unit: str | None = None,
                  residuals: bool = True) -> sp.Symbol:
        """A position constraint ``phi(q) = 0``; returns its multiplier. Unless ``residuals``
        is False, records ``<name>_residual`` = phi (measured against ``scale``, in
        ``unit``) and ``<name>_velocity_residual`` = G v."""
        phi = sp.sympify(phi)
        self._check_symbols(f"constraint {name!r}", [phi], self._parameter_symbols() | set(self.coordinates))
        multiplier = self._constraint(name, "holonomic", phi, reaction)
        if residuals:
            row = [_partial(phi, q) for q in self.coordinates]
            self.residual(f"{name}_residual", phi, scale=scale, level="position", unit=unit)
            self.residual(f"{name}_velocity_residual", self._dot(row), scale=self._bound(row), level="velocity",
                          unit=f"{unit}/s" if unit else None)
        return multiplier

    def nonholonomic(self, name: str, row, *, reaction: str | None = None, scale=None, unit: str | None = None,
                     residuals: bool = True) -> sp.Symbol:
        """A velocity constraint ``row(t, q) . v = 0``; returns its multiplier. Unless
        ``residuals`` is False, records ``<name>_residual`` = row . v, measured against
        ``scale`` (default ``|row| |v|``, the largest it can be; 1 if that depends on t).
        ``row`` may also be one formula linear in the velocities (a point's velocity along
        an axis, ``RigidBody.velocity``): its coefficients are the row."""
        if isinstance(row, sp.Basic) and not isinstance(row, sp.MatrixBase):
            row = self._row_of(name, row)
        row = self._expand_extras(list(row))
        if len(row) != len(self.coordinates):
            raise UsageError(f"constraint {name!r}: {len(row)} entries, one per coordinate ({len(self.coordinates)})")
        self._check_symbols(f"constraint {name!r}", row, self._parameter_symbols() | set(self.coordinates) | {self.t})
        multiplier = self._constraint(name, "nonholonomic", [sp.sympify(entry) for entry in row], reaction)
        if residuals:
            if scale is None:  # a scale is of (q, v) only: a row that turns with time gets none
                scale = self._bound(row) if self.t not in self._bound(row).free_symbols else sp.Integer(1)
            self.residual(f"{name}_residual", self._dot(row), scale=scale, level="velocity", unit=unit)
        return multiplier

    def reaction(self, name: str, expression=None, *, help: str = "", unit: str | None = None,
                 one_sided: str | None = None) -> sp.Symbol:
        """The physical reaction of a constraint as a formula of its multiplier (default:
        the multiplier itself); ``one_sided`` says what a negative value means for a device
        that can only pull (or push). Returns the reaction's symbol (for arrows)."""
        if name not in self.reactions:
            raise UsageError(f"reaction {name!r}: no constraint has it (reactions: {', '.join(self.reactions) or 'none'})")
        reaction = self.reactions[name]
        if expression is not None:
            expression = sp.sympify(self._expand_extras([expression])[0])
            self._check_symbols(f"reaction {name!r}", [expression],
                                self._state_symbols(time=True) | {c.multiplier for c in self.constraints})
            reaction.expression = expression
        reaction.help, reaction.unit, reaction.one_sided = str(help), unit, one_sided
        if unit:
            self.units[name] = unit
        return reaction.symbol

    def residual(self, name: str, expression, *, scale=1, level: str, unit: str | None = None) -> None:
        """A recorded residual: ``expression`` of (t, q, v) that is 0 on the exact solution,
        ``scale`` (of q and v) the size it is measured against, ``level`` position or velocity."""
        self._claim(name, "residual")
        if "residual" not in name:
            raise UsageError(f"residual {name!r}: its name must contain 'residual'")
        if level not in LEVELS:
            raise UsageError(f"residual {name!r}: level must be one of {', '.join(LEVELS)}, got {level!r}")
        expression, scale = (sp.sympify(e) for e in self._expand_extras([expression, scale]))
        self._check_symbols(f"residual {name!r}", [expression], self._state_symbols(time=True))
        self._check_symbols(f"residual {name!r} scale", [scale], self._state_symbols(time=False))
        self.residuals.append(_Channel(name, expression, unit, scale=scale, level=level))
        if unit:
            self.units[name] = unit

    def extra(self, name: str, expression, *, unit: str | None = None, conserved: bool = False) -> sp.Symbol:
        """Another recorded quantity (an energy, a driver input); ``conserved`` if it is an
        exact invariant of the model. Returns its symbol: later formulas may use it."""
        self._claim(name, "extra")
        expression = sp.sympify(self._expand_extras([expression])[0])
        self._check_symbols(f"extra {name!r}", [expression], self._state_symbols(time=True))
        self.extras.append(_Channel(name, expression, unit, conserved=bool(conserved)))
        if unit:
            self.units[name] = unit
        symbol = sp.Symbol(name, real=True)
        self._extra_definitions[symbol] = expression
        return symbol

    def reference(self, name: str, field: str, closed_form: str, *, quantity: str | None = None,
                  inputs: Mapping[str, str] | None = None) -> None:
        """Compare the recorded ``field`` with a closed form the analysis knows
        (``analyze.references``, e.g. ``planar_pendulum``) in every run that meets its
        premises, as the error ``name``. ``quantity``: what of its solution the field is
        (default: the field's name); ``inputs``: its input -> this model's parameter,
        coordinate or velocity, where the names differ."""
        from analyze import references  # numpy only; the closed form itself loads when checked

        self._claim(name, "reference")
        recorded = [s.name for s in self.coordinates + self.velocities] + list(self.reactions) + \
            [c.name for c in self.residuals + self.extras]
        if field not in recorded:
            raise UsageError(f"reference {name!r}: no recorded field {field!r} (fields: {', '.join(recorded)})")
        solution = references.closed_form(closed_form)
        if solution is None:
            raise UsageError(f"reference {name!r}: unknown closed form {closed_form!r} "
                             f"(known: {', '.join(references.known())})")
        quantity = field if quantity is None else quantity
        if quantity not in solution.quantities:
            raise UsageError(f"reference {name!r}: closed form {closed_form!r} gives no {quantity!r} "
                             f"(it gives: {', '.join(solution.quantities)})")
        inputs = dict(inputs or {})
        for own in inputs:
            if own not in (*solution.parameters, *solution.initial):
                raise UsageError(f"reference {name!r}: closed form {closed_form!r} has no input {own!r}")
        parameters, state = {p.name for p in self.parameters}, {s.name for s in self.coordinates + self.velocities}
        for own in (*solution.parameters, *solution.initial):
            ours, kind = inputs.get(own, own), ("parameter" if own in solution.parameters else "coordinate or velocity")
            if ours not in (parameters if own in solution.parameters else state):
                raise UsageError(f"reference {name!r}: input {own!r} of {closed_form!r} needs a {kind} "
                                 f"{ours!r}, which the model has not (map it: inputs={{{own!r}: ...}})")
        self.references.append({"name": name, "field": field, "closed_form": closed_form}
                               | ({"quantity": quantity} if quantity != field else {})
                               | ({"inputs": inputs} if inputs else {}))

    def initial_state(self, **values) -> None:
        """The default initial state: numbers or formulas of the parameters, by coordinate
        and velocity name; what is not given is 0. It must satisfy every constraint."""
        known = {s.name for s in self.coordinates + self.velocities}
        for name, value in values.items():
            if name not in known:
                raise UsageError(f"initial state: {name!r} is not a coordinate or velocity (known: {', '.join(sorted(known))})")
            value = sp.sympify(value)
            self._check_symbols(f"initial state {name!r}", [value], self._parameter_symbols())
            self._initial[name] = value

    def run_defaults(self, *, duration: float, rtol: float, atol: float) -> None:
        self.duration, self.rtol, self.atol = float(duration), float(rtol), float(atol)

    def draw(self, *, points: Mapping[str, Sequence], links: Sequence[Sequence[str]] = (),
             bodies: Sequence[str] = (), arrows: Mapping[str, tuple] | None = None, trails: Sequence[str] = (),
             size=1, y_down: bool = False) -> None:
        """The drawing, in the plane or in space: ``points`` name -> (x, y) formulas, or (x, y,
        z) with z up, every point alike; ``links`` (name, from, to); ``bodies`` and ``trails``
        point names; ``arrows`` name -> (point, force formulas, as many as a point's); ``size``
        the mechanism's size; ``y_down`` (planar) the y axis points down. Formulas may use
        every recorded field and the multipliers."""
        allowed = self._state_symbols(time=True) | {c.multiplier for c in self.constraints} \
            | {r.symbol for r in self.reactions.values()} | set(self._extra_definitions)
        if not points:
            raise UsageError("draw: needs at least one point")
        dimensions = len(next(iter(points.values())))
        points = {name: self._pair(f"point {name!r}", xy, allowed, dimensions) for name, xy in points.items()}
        arrows = {name: (at, self._pair(f"arrow {name!r}", vector, allowed, dimensions))
                  for name, (at, vector) in (arrows or {}).items()}
        links = [tuple(link) for link in links]
        named = [(f"link {link[0]!r}", p) for link in links for p in link[1:]] + [("bodies", p) for p in bodies] \
            + [("trails", p) for p in trails] + [(f"arrow {name!r}", at) for name, (at, _) in arrows.items()]
        for where, point in named:
            if point not in points:
                raise UsageError(f"draw: {where} names the point {point!r}, which is not among the points")
        size = sp.sympify(size)
        self._check_symbols("draw size", [size], allowed)
        self.drawing = _Drawing(points, links, list(bodies), arrows, list(trails), size, bool(y_down))

    # ------------------------------------------------------------ checks

    def _claim(self, name: str, what: str) -> None:
        if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name) or name.startswith("_"):
            raise UsageError(f"{what} name {name!r}: must be a Python identifier not starting with '_'")
        if name in RESERVED:
            raise UsageError(f"{what} name {name!r} is reserved (time, a module or a function of the formulas)")
        if name in self._names:
            raise UsageError(f"{what} name {name!r} is used twice")
        self._names.add(name)

    def in_row_order(self) -> list[_Constraint]:
        """The constraints in the order of G's rows: the holonomic ones first."""
        return sorted(self.constraints, key=lambda c: c.kind != "holonomic")

    def _constraint(self, name: str, kind: str, expression, reaction: str | None) -> sp.Symbol:
        if any(c.name == name for c in self.constraints):
            raise UsageError(f"constraint name {name!r} is used twice")
        reaction = reaction or f"{name}_reaction"
        self._claim(reaction, "reaction")
        multiplier = sp.Symbol(f"lambda_{name}", real=True)
        self._claim(multiplier.name, "multiplier")
        self.constraints.append(_Constraint(name, kind, expression, multiplier, reaction))
        self.reactions[reaction] = _Reaction(reaction, sp.Symbol(reaction, real=True), multiplier)
        return multiplier

    def _check_symbols(self, where: str, expressions, allowed: set) -> None:
        for expression in expressions:
            try:
                unknown = sp.sympify(expression).free_symbols - allowed
            except (sp.SympifyError, TypeError) as error:
                raise UsageError(f"{where}: not a formula: {error}") from None
            if unknown:
                names = ", ".join(sorted(s.name for s in unknown))
                raise UsageError(f"{where}: uses {names}, which it may not (it may use: {self._kinds(allowed)})")

    def _kinds(self, allowed: set) -> str:
        """What the symbols ``allowed`` are, in words."""
        kinds = {"t": {self.t}, "parameters": self._parameter_symbols(), "coordinates": set(self.coordinates),
                 "velocities": set(self.velocities), "multipliers": {c.multiplier for c in self.constraints},
                 "reactions": {r.symbol for r in self.reactions.values()}, "extras": set(self._extra_definitions)}
        return ", ".join(kind for kind, symbols in kinds.items() if symbols and symbols <= allowed)

    def _parameter_symbols(self) -> set:
        return {self._symbols[p.name] for p in self.parameters}

    def _state_symbols(self, time: bool) -> set:
        return self._parameter_symbols() | set(self.coordinates) | set(self.velocities) | ({self.t} if time else set())

    def _expand_extras(self, expressions: list) -> list:
        """Extras used in a formula stand for their definitions."""
        return [sp.sympify(e).xreplace(self._extra_definitions) for e in expressions]

    def _pair(self, where: str, xy, allowed: set, dimensions: int) -> tuple:
        if dimensions not in (2, 3) or len(xy) != dimensions:
            want = "two formulas (x, y)" if dimensions == 2 else "three formulas (x, y, z)" if dimensions == 3 else \
                "two formulas (x, y) or three (x, y, z)"
            raise UsageError(f"draw: {where} needs {want}, as the first point has, got {len(xy)}")
        xy = tuple(sp.sympify(e) for e in xy)
        self._check_symbols(f"draw: {where}", xy, allowed)
        return xy

    def _row_of(self, name: str, expression) -> list:
        expression = sp.sympify(self._expand_extras([expression])[0])
        row = [sp.diff(expression, v) for v in self.velocities]
        rest = sp.expand(expression - self._dot(row))
        if any(v in entry.free_symbols for entry in row for v in self.velocities) or rest != 0:
            raise UsageError(f"constraint {name!r}: not linear in the velocities (nor zero at rest): {_short(expression)}")
        return row

    def _dot(self, row) -> sp.Expr:
        return sum((sp.sympify(a) * v for a, v in zip(row, self.velocities)), sp.Integer(0))

    def _bound(self, row) -> sp.Expr:
        """``|row| |v|``: the largest ``row . v`` can be (Cauchy-Schwarz)."""
        return sp.sqrt(sum(sp.sympify(a) ** 2 for a in row)) * sp.sqrt(sum(v ** 2 for v in self.velocities))


class RigidBody:
    """A body ``Mechanism.rigid_body`` declared: ``rotation`` (body axes to the world's),
    ``angular_velocity`` (in the world's axes) and ``body_angular_velocity``, as formulas of
    the coordinates and velocities."""

    def __init__(self, m: Mechanism, name, mass, inertia, origin, centre, rotation, body_angular_velocity,
                 angular_velocity):
        self._m, self.name, self.mass, self.inertia = m, name, mass, inertia
        self.origin, self.centre, self.rotation = origin, centre, rotation
        self.body_angular_velocity, self.angular_velocity = body_angular_velocity, angular_velocity
        # the rate of the centre's position formula (in Euler parameters of low degree in e, where
        # w x r, equal on |e| = 1, is of degree 5)
        self.centre_velocity = self._rate(sp.Matrix(self.point(centre)))
        w = body_angular_velocity
        # the physical kinetic energy (without the spare term of Euler parameters), for extras
        self.kinetic_energy = mass * self.centre_velocity.dot(self.centre_velocity) / 2 + (w.T * inertia * w)[0] / 2
        self.potential_energy = sp.Integer(0)  # in gravity: -m g . (centre of mass)

    def point(self, local) -> tuple:
        """The world position (x, y, z) of the body's point at ``local`` in its own axes."""
        local = self._m._triple(self.name, "point", local)
        return tuple(self.origin + self.rotation * local)

    def velocity(self, at) -> sp.Matrix:
        """The velocity of the body's material point that is at the world position ``at``
        (formulas: the point of contact of a wheel, which is no fixed point of it), linear in
        the velocities: the origin's velocity plus ``w x (at - origin)``."""
        at = self._m._triple(self.name, "velocity point", at)
        return self._rate(self.origin) + self.angular_velocity.cross(at - self.origin)

    def _rate(self, position: sp.Matrix) -> sp.Matrix:
        m = self._m
        return sum((position.diff(q) * v for q, v in zip(m.coordinates, m.velocities)), sp.zeros(*position.shape))

    def angular_momentum(self, about=(0, 0, 0)) -> sp.Matrix:
        """The angular momentum about the world point ``about``, in the world's axes:
        ``R J w + m (c - about) x c'`` (``c`` the centre of mass)."""
        about = self._m._triple(self.name, "about", about)
        arm = sp.Matrix(self.point(self.centre)) - about
        return self.rotation * self.inertia * self.body_angular_velocity + self.mass * arm.cross(self.centre_velocity)

    def axis(self, i: int) -> tuple:
        """The body's axis ``i`` (0, 1, 2: its x, y, z) in the world's axes."""
        return tuple(self.rotation[:, i])


def _unit(axis: str) -> sp.Matrix:
    return sp.Matrix([int(axis == c) for c in "xyz"])


def _axis_rotation(axis: str, angle) -> sp.Matrix:
    c, s = sp.cos(angle), sp.sin(angle)
    return {"x": sp.Matrix([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "y": sp.Matrix([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": sp.Matrix([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def _quaternion_L(e) -> sp.Matrix:
    """Nikravesh's ``L(e)``: the body's angular velocity is ``2 L(e) e'`` (for a unit ``e``)."""
    e0, e1, e2, e3 = e
    return sp.Matrix([[-e1, e0, e3, -e2], [-e2, -e3, e0, e1], [-e3, e2, -e1, e0]])


def _quaternion_E(e) -> sp.Matrix:
    """Nikravesh's ``E(e)``: ``R(e) = E L^T``, the world's angular velocity ``2 E(e) e'``."""
    e0, e1, e2, e3 = e
    return sp.Matrix([[-e1, e0, -e3, e2], [-e2, e3, e0, -e1], [-e3, -e2, e1, e0]])


def _quaternion_rotation(e) -> sp.Matrix:
    """``R(e) = E(e) L(e)^T``, the rotation of the unit quaternion ``e`` (quadratic in ``e``:
    off the unit sphere it is the rotation scaled by ``|e|^2``, as the drift makes it)."""
    return _quaternion_E(e) * _quaternion_L(e).T


# ---------------------------------------------------------------- derivation


@dataclass
class Equations:
    """Everything the Model's functions compute, as sympy expressions."""

    mass_matrix: sp.Matrix
    forces: sp.Matrix
    constraint_matrix: sp.Matrix  # G: holonomic rows, then velocity constraints
    gamma: sp.Matrix
    phi: sp.Matrix | None
    reactions: list
    initial_q: list
    initial_v: list
    residual_scales: list


def derive(m: Mechanism) -> Equations:
    """G, gamma and the rest of a complete declaration."""
    n = len(m.coordinates)
    if not n:
        raise UsageError("no coordinate declared")
    if m._kinetic is not None:
        mass_matrix, forces = lagrange(m)
    elif m._generalized is not None or m._potential != 0:
        raise UsageError("kinetic_energy(...) is not declared (the declaration by energies needs it)")
    elif m._mass_matrix is None or m._forces is None:
        raise UsageError(f"{'mass_matrix' if m._mass_matrix is None else 'forces'}(...) is not declared")
    else:
        mass_matrix, forces = m._mass_matrix, m._forces
    if mass_matrix.shape != (n, n):
        raise UsageError(f"mass matrix: {mass_matrix.shape[0]}x{mass_matrix.shape[1]}, must be {n}x{n} "
                         f"(one row and column per coordinate)")
    if forces.shape != (n, 1):
        raise UsageError(f"forces: {len(forces)} entries, must be {n} (one per coordinate)")
    if not m.constraints:
        raise UsageError("no constraint declared (holonomic(...) or nonholonomic(...))")
    constraints = m.in_row_order()
    holonomic = [c for c in constraints if c.kind == "holonomic"]
    G = sp.Matrix([[_partial(c.expression, q) for q in m.coordinates] if c.kind == "holonomic" else c.expression
                   for c in constraints])
    v = sp.Matrix(m.velocities)
    # dG/dt along the motion: through q (dG/dq_j v_j) and through t itself (a steering input)
    # entry by entry, through the coordinates it has: G.diff(q) for every q was a chain's n^3
    index = {q: i for i, q in enumerate(m.coordinates)}
    G_rate = G.applyfunc(lambda entry: sp.Add(*(entry.diff(q) * m.velocities[index[q]] for q in _in_order(
        entry.free_symbols, index))) + entry.diff(m.t))
    gamma = -(G_rate * v)
    return Equations(
        mass_matrix=mass_matrix, forces=forces, constraint_matrix=G, gamma=gamma,
        phi=sp.Matrix([c.expression for c in holonomic]) if holonomic else None,
        reactions=[m.reactions[c.reaction].expression for c in constraints],
        initial_q=[m._initial.get(q.name, sp.Integer(0)) for q in m.coordinates],
        initial_v=[m._initial.get(v.name, sp.Integer(0)) for v in m.velocities],
        residual_scales=[r.scale for r in m.residuals],
    )


def lagrange(m: Mechanism) -> tuple[sp.Matrix, sp.Matrix]:
    """``M(q)`` and ``f(t, q, v)`` of a declaration by energies, by Lagrange's equations
    ``d/dt(dT/dv) - dT/dq + dV/dq = Q + G^T lam``. With ``T = v^T M(q) v / 2``,
    ``d/dt(dT/dv) = M dv/dt + (dM/dt) v``, so ``f = Q - dV/dq + dT/dq - (dM/dt) v``: the
    velocity-quadratic (centrifugal, Coriolis, gyroscopic) terms are the last two, written
    with the Christoffel symbols of ``M``, ``-sum_jk (d_k M_ij + d_j M_ik - d_i M_jk)/2 v_j v_k``:
    derivatives of ``M``'s small entries, not of the whole of ``T`` (whose product-rule
    trees made the heavy top's forces ten times longer to generate)."""
    q, v = m.coordinates, m.velocities
    n = len(q)
    polynomial = m._kinetic.is_polynomial(*q)

    def tidy(expression):
        return sp.expand(expression) if polynomial else expression

    M = hessian(m._kinetic, v).applyfunc(tidy)
    # d M_ij / d q_k, only where M_ij has q_k: a chain's M is constant, its n^3 derivatives all 0
    index = {qk: k for k, qk in enumerate(q)}
    dM = {}
    for (i, j), entry in M.todok().items():
        for qk in _in_order(entry.free_symbols, index):
            if (derivative := entry.diff(qk)) != 0:
                dM[index[qk], i, j] = derivative
    zero = sp.Integer(0)
    d = lambda k, i, j: dM.get((k, i, j), zero)  # noqa: E731  (d M_ij / d q_k)
    # the Christoffel symbol of (i, j <= k) has d(k, i, j), d(j, i, k) and d(i, j, k): only those
    # that name a nonzero one can be nonzero; d(a, b, c) is in those of (b, {a, c}) and (a, {b, c})
    named = set()
    for a, b, c in dM:
        named |= {(b, *sorted((c, a))), (a, *sorted((b, c)))}
    terms: list[list] = [[] for _ in range(n)]
    for i, j, k in sorted(named):
        symbol = d(k, i, j) + d(j, i, k) - d(i, j, k) if j != k else d(j, i, j) - d(i, j, j) / 2
        symbol = tidy(symbol)
        if symbol != 0:
            terms[i].append(-symbol * v[j] * v[k])
    quadratic = [sp.Add(*row) for row in terms]
    applied = m._generalized if m._generalized is not None else sp.zeros(n, 1)
    forces = applied - sp.Matrix([m._potential]).jacobian(sp.Matrix(q)).T + sp.Matrix(quadratic)
    return M, forces


def hessian(f, variables) -> sp.Matrix:
    """sympy's ``hessian(f, variables)``, with ``f`` differentiated once per row (sympy's
    does it again for every entry: n^2 derivatives of all of ``f``, a chain's minutes)."""
    n = len(variables)
    gradient = [sp.diff(f, x) for x in variables]
    H = sp.zeros(n, n)
    for i in range(n):
        for j in range(i, n):
            H[i, j] = H[j, i] = _partial(gradient[i], variables[j])
    return H


def _partial(expression, symbol):
    """d expression / d symbol: 0 at once where the symbol is not in it (sympy's diff costs
    a millisecond even then; a chain's rows are mostly such zeros)."""
    expression = sp.sympify(expression)
    return sp.diff(expression, symbol) if symbol in expression.free_symbols else sp.Integer(0)


def _in_order(symbols: set, index: Mapping) -> list:
    """Those of ``symbols`` that ``index`` numbers (coordinates), in its order."""
    return sorted((s for s in symbols if s in index), key=index.__getitem__)


def _short(expression) -> str:
    """A formula in a one-line message: cut, a rigid body's are thousands of characters."""
    text = str(expression)
    return text if len(text) <= 80 else text[:77] + "..."


def _check_quadratic_form(T, velocities) -> None:
    """Refuse a kinetic energy that is not ``v^T M(q) v / 2``: an ``M`` that depends on the
    velocities, or terms of degree 0 or 1 in them (a moving frame's). With a Hessian free of
    ``v``, ``T - v^T M v / 2`` is affine in ``v``: it vanishes if its value and gradient at
    ``v = 0`` do (substitutions, cheap where expanding the whole of ``T`` is not)."""
    H = hessian(T, velocities)
    if any(set(velocities) & entry.free_symbols for entry in H):
        raise UsageError("kinetic energy: not quadratic in the velocities (its Hessian depends on them)")
    at_rest = {v: 0 for v in velocities}
    lower = [T.xreplace(at_rest), *(sp.diff(T, v).xreplace(at_rest) for v in velocities)]
    rng = random.Random(0)
    for term in lower:
        if sp.expand(term) == 0:
            continue
        for _ in range(3):  # what expand does not settle (trigonometric identities), at random points
            point = {s: sp.Float(rng.uniform(0.3, 1.7)) for s in term.free_symbols}
            if abs(float(term.xreplace(point).evalf())) > 1e-12:
                raise UsageError(f"kinetic energy: not a quadratic form in the velocities (it has terms of "
                                 f"degree 0 or 1 in them: {_short(term)})")


def check_initial_state(m: Mechanism, eq: Equations, tolerance: float = 1e-9) -> None:
    """Refuse a default initial state (at the default parameters) that violates a constraint,
    in position (phi) or in velocity (G v)."""
    defaults = {m._symbols[p.name]: p.default for p in m.parameters}
    state = dict(zip(m.coordinates, (sp.sympify(e).xreplace(defaults) for e in eq.initial_q)))
    state |= dict(zip(m.velocities, (sp.sympify(e).xreplace(defaults) for e in eq.initial_v)))
    size = max([1.0, *(abs(float(value)) for value in state.values())])
    at_start = defaults | state | {m.t: 0}
    ordered = m.in_row_order()
    checks = [(c.name, "phi", c.expression) for c in ordered if c.kind == "holonomic"]
    checks += [(c.name, "G v", expression) for c, expression in zip(ordered, eq.constraint_matrix * sp.Matrix(m.velocities))]
    for name, level, expression in checks:
        value = float(sp.sympify(expression).xreplace(at_start).evalf())
        if abs(value) > tolerance * size:
            raise UsageError(f"the default initial state violates the constraint {name!r}: {level} = {value:.3g}, must be 0")


# ---------------------------------------------------------------- the description


def description(m: Mechanism) -> dict:
    """The model description a recording carries (docs/model-description.md)."""
    reactions = [m.reactions[c.reaction] for c in m.in_row_order()]
    return {
        "schema": DESCRIPTION_SCHEMA,
        "name": m.name,
        "summary": m.summary,
        **({"mechanism": m.mechanism} if m.mechanism else {}),
        "parameters": [{"name": p.name, "default": p.default, "help": p.help}
                       | ({"unit": p.unit} if p.unit else {}) | ({"positive": True} if p.positive else {})
                       for p in m.parameters],
        "coordinates": [q.name for q in m.coordinates],
        "velocities": [v.name for v in m.velocities],
        "units": dict(m.units),
        "reactions": [{"name": r.name} | ({"help": r.help} if r.help else {})
                      | ({"one_sided": r.one_sided} if r.one_sided else {}) for r in reactions],
        "residuals": [{"name": r.name, "expression": str(r.expression), "scale": str(r.scale), "level": r.level}
                      for r in m.residuals],
        "extras": [{"name": e.name, "expression": str(e.expression)} | ({"conserved": True} if e.conserved else {})
                   for e in m.extras],
        **({"references": m.references} if m.references else {}),
        "geometry": _geometry(m),
    }


def _geometry(m: Mechanism) -> dict:
    if m.drawing is None:
        raise UsageError("draw(...) is not declared: the replay needs to know how to draw the mechanism")
    drawing, in_fields = m.drawing, _multipliers_as_reactions(m)

    def formula(expression) -> str:
        return str(expression.xreplace(in_fields))

    return {
        "y_down": drawing.y_down,
        "size": formula(drawing.size),
        "points": {name: [formula(e) for e in xyz] for name, xyz in drawing.points.items()},
        "links": [{"name": name, "from": a, "to": b} for name, a, b in drawing.links],
        "bodies": drawing.bodies,
        "arrows": [{"name": name, "at": at, "vector": [formula(e) for e in vector]}
                   for name, (at, vector) in drawing.arrows.items()],
        "trails": drawing.trails,
    }


def _multipliers_as_reactions(m: Mechanism) -> dict:
    """Each multiplier as a formula of its recorded reaction: a recording has no multipliers."""
    drawn = set().union(*(e.free_symbols for _, xy in m.drawing.arrows.values() for e in xy),
                        *(e.free_symbols for xy in m.drawing.points.values() for e in xy), m.drawing.size.free_symbols)
    replacements = {}
    for constraint in m.constraints:
        if constraint.multiplier not in drawn:
            continue
        reaction = m.reactions[constraint.reaction]
        solutions = sp.solve(sp.Eq(reaction.symbol, reaction.expression), constraint.multiplier)
        if len(solutions) != 1:
            raise UsageError(f"draw: uses the multiplier of {constraint.name!r}, whose reaction {reaction.name!r} "
                             f"cannot be solved for it: draw with {reaction.name!r} instead")
        replacements[constraint.multiplier] = solutions[0]
    return replacements


# ---------------------------------------------------------------- code generation


@dataclass
class _Function:
    name: str
    args: tuple[str, ...]
    outputs: list  # sympy expressions, flattened row by row
    shape: tuple[int, ...]  # per sample
    common: tuple | None = None  # its common subexpressions, once found (_cse)


def _functions(m: Mechanism, eq: Equations) -> list[_Function]:
    n, k = len(m.coordinates), len(eq.reactions)
    return [
        _Function("mass_matrix", ("_q", "_p"), list(eq.mass_matrix), (n, n)),
        _Function("forces", ("t", "_q", "_v", "_p"), list(eq.forces), (n,)),
        _Function("constraint_matrix", ("t", "_q", "_p"), list(eq.constraint_matrix), (k, n)),
        _Function("gamma", ("t", "_q", "_v", "_p"), list(eq.gamma), (k,)),
        _Function("physical_reactions", ("t", "_q", "_v", "_lam", "_p"), list(eq.reactions), (k,)),
        _Function("residual_values", ("t", "_q", "_v", "_p"), [r.expression for r in m.residuals], (len(m.residuals),)),
        _Function("extra_values", ("t", "_q", "_v", "_p"), [e.expression for e in m.extras], (len(m.extras),)),
    ]


def _unpacking(m: Mechanism, args: tuple[str, ...], batch: bool) -> list[tuple[sp.Symbol, str]]:
    """(symbol, how the generated code reads it from the arguments) for every name an argument holds."""
    column = "[:, {}]" if batch else "[{}]"
    reads = []
    if "_q" in args:
        reads += [(q, "_q" + column.format(i)) for i, q in enumerate(m.coordinates)]
    if "_v" in args:
        reads += [(v, "_v" + column.format(i)) for i, v in enumerate(m.velocities)]
    if "_lam" in args:
        reads += [(c.multiplier, "_lam" + column.format(i)) for i, c in enumerate(m.in_row_order())]
    reads += [(m._symbols[p.name], f"_p[{i}]") for i, p in enumerate(m.parameters)]
    return reads


def _cse(function: _Function) -> tuple:
    """sympy's common subexpressions of a function's outputs, found once for its scalar and
    batch variants (on a rigid body's forces, most of the generation's time)."""
    if function.common is None:
        function.common = sp.cse(function.outputs, symbols=sp.numbered_symbols("_c"))
    return function.common


def _body(m: Mechanism, function: _Function, printer, batch: bool) -> tuple[list[str], list[str]]:
    """The lines that read the arguments and compute common subexpressions, and each output."""
    replacements, reduced = _cse(function)
    used = set().union(set(), *(e.free_symbols for e in reduced), *(e.free_symbols for _, e in replacements))
    lines = [f"    {symbol.name} = {read}" for symbol, read in _unpacking(m, function.args, batch) if symbol in used]
    lines += [f"    {symbol.name} = {printer.doprint(expression)}" for symbol, expression in replacements]
    # a constant output as a float: numba builds an array from a tuple of one type only
    return lines, [repr(float(e)) if e.is_Number else printer.doprint(e) for e in reduced]


def _scalar(m: Mechanism, function: _Function) -> str:
    lines, outputs = _body(m, function, SCALAR_PRINTER, batch=False)
    if not outputs:
        value = "numpy.zeros(0)"
    elif len(function.shape) == 1:
        value = f"numpy.array(({', '.join(outputs)},))"
    else:
        columns = function.shape[1]
        rows = [f"({', '.join(outputs[i:i + columns])},)" for i in range(0, len(outputs), columns)]
        value = f"numpy.array(({', '.join(rows)},))"
    return "\n".join([f"def {function.name}({', '.join(function.args)}):", *lines, f"    return {value}"])


def _batch(m: Mechanism, function: _Function) -> str:
    lines, outputs = _body(m, function, BATCH_PRINTER, batch=True)
    count = "len(_q)"
    arrays = [f"    {arg} = numpy.asarray({arg}, dtype=float)" for arg in function.args if arg != "_p"]
    shape = ", ".join([count, *map(str, function.shape)])
    body = [*arrays, *lines, f"    _out = numpy.zeros(({shape}))"]
    for index, (expression, output) in enumerate(zip(function.outputs, outputs)):
        if expression != 0:
            position = divmod(index, function.shape[1]) if len(function.shape) == 2 else (index,)
            body.append(f"    _out[:, {', '.join(map(str, position))}] = {output}")
    return "\n".join([f"def batch_{function.name}({', '.join(function.args)}):", *body, "    return _out"])


def _plain(m: Mechanism, name: str, args: tuple[str, ...], outputs: list) -> str:
    return _scalar(m, _Function(name, args, outputs, (len(outputs),)))


def _initial_state(m: Mechanism, eq: Equations) -> str:
    q0 = _plain(m, "_initial_q", ("_p",), eq.initial_q)
    v0 = _plain(m, "_initial_v", ("_p",), eq.initial_v)
    return f"{q0}\n\n\n{v0}\n\n\ndef initial_state(_p):\n    return _initial_q(_p), _initial_v(_p)"


def module_source(m: Mechanism, origin: str, progress: bool | None = False, delay: float = 0.0) -> str:
    """The Python module that defines ``MODEL``, the ``Model`` of declaration ``m``.
    ``progress``: a bar of its steps on stderr (None: only on a terminal), shown once they
    have taken ``delay`` seconds (a chain of 200 bodies takes minutes; a pendulum, none)."""
    with progress_bar(None, f"deriving {m.name}", "step", progress, delay=delay) as bar:
        def step(what: str, make, *args):
            shown = not bar.disable and bar.last_print_t >= bar.start_t + bar.delay  # a refresh would show it now
            bar.set_postfix_str(what, refresh=shown)
            value = make(*args)
            bar.update()
            return value

        eq = step("equations of motion", derive, m)
        step("initial state", check_initial_state, m, eq)
        describe = step("description", description, m)  # before anything is printed: the drawing is checked here
        functions = _functions(m, eq)
        bar.total = 5 + 2 * len(functions)  # the steps above, and below: each function twice, the scales, the model
        parts = [f'"""The model {m.name!r}, generated by simulate.models.builder from {origin}. Do not edit:\n'
                 f'the builder writes it again whenever that file or the builder changes."""',
                 "import functools  # noqa: F401 (the batch printer may call functools.reduce)\n"
                 "import math  # noqa: F401\n\nimport numpy\n\n"
                 "from simulate.models.base import BatchFunctions, Model, Parameter",
                 _initial_state(m, eq)]
        parts += [step(f"code of {function.name}", _scalar, m, function) for function in functions]
        if eq.phi is not None:
            parts.append(_plain(m, "phi", ("_q", "_p"), list(eq.phi)))
        parts.append(step("code of the residual scales", _plain, m, "residual_scales", ("_q", "_v", "_p"),
                          eq.residual_scales))
        parts += [step(f"batch code of {function.name}", _batch, m, function) for function in functions]
        parts.append(step("the model", _model, m, functions, eq, describe))
    return "\n\n\n".join(parts) + "\n"


def _model(m: Mechanism, functions: list[_Function], eq: Equations, describe: dict) -> str:
    def cli_help(p: _Parameter) -> str:
        return f"{p.help} [{p.unit}]" if p.unit else p.help

    parameters = "".join(f"\n        Parameter({p.name!r}, {p.default!r}, {cli_help(p)!r}, positive={p.positive}, "
                         f"limit={p.limit!r}{f', below={p.below!r}' if math.isfinite(p.below) else ''})," for p in m.parameters)
    reactions = [m.reactions[c.reaction] for c in m.in_row_order()]
    one_sided = {r.name: r.one_sided for r in reactions if r.one_sided}
    names = [f.name for f in functions]
    return "\n".join([
        "MODEL = Model(",
        f"    name={m.name!r},",
        f"    summary={m.summary!r},",
        f"    parameters=({parameters}\n    ),",
        f"    coordinates={tuple(q.name for q in m.coordinates)!r},",
        f"    velocities={tuple(v.name for v in m.velocities)!r},",
        f"    reactions={tuple(r.name for r in reactions)!r},",
        f"    residuals={tuple(r.name for r in m.residuals)!r},",
        f"    extras={tuple(e.name for e in m.extras)!r},",
        f"    default_rtol={m.rtol!r},",
        f"    default_atol={m.atol!r},",
        f"    default_duration={m.duration!r},",
        "    initial_state=initial_state,",
        *[f"    {name}={name}," for name in names],
        "    residual_scales=residual_scales,",
        f"    phi={'phi' if eq.phi is not None else 'None'},",
        f"    one_sided_reactions={one_sided!r},",
        f"    description={pprint.pformat(describe, indent=4, width=100, sort_dicts=False)},",
        f"    batch=BatchFunctions({', '.join(f'{name}=batch_{name}' for name in names)}),",
        ")",
    ])


def declared_mechanism(namespace: Mapping) -> Mechanism:
    """The ``MODEL`` a declaration file defined."""
    model = namespace.get("MODEL")
    if model is None:
        raise UsageError("defines no MODEL (the file must end with MODEL = Mechanism(...))")
    if not isinstance(model, Mechanism):
        raise UsageError(f"MODEL must be a simulate.models.builder.Mechanism, got {type(model).__name__}")
    return model


__all__ = ["Mechanism", "derive", "description", "module_source"]
