"""MuJoCo runs recorded through the logging API (``simulate/log.py``; docs/mujoco.md).

    >>> from simulate.mujoco import MujocoRecorder, load_model
    >>> model = load_model("examples/four-bar.xml"); data = mujoco.MjData(model)
    >>> with MujocoRecorder(model, data, "runs/four-bar.mcap") as rec:   # records the state now
    ...     for _ in range(10_000):
    ...         data.ctrl[:] = my_controller(data)
    ...         mujoco.mj_step(model, data)
    ...         rec.sample()                                          # after every step

Any MJCF model is described from its own structure: ``qpos`` and ``qvel`` as coordinates and
velocities, the world positions of its bodies and sites (and the quaternions and tendon
lengths its equalities use) as measured fields, every equality's violation as residual
formulas of those fields (the arithmetic of MuJoCo's ``mj_instantiateEquality``), the
equality rows' ``efc_force`` as reactions, ``|e|^2 - 1`` of every free and ball joint's
quaternion, and the energy where the model enables it. ``mujoco`` is imported when a model
is loaded, never by ``simulate --help``.

Cost: after an Euler, implicit or implicitfast ``mj_step``, MuJoCo's derived quantities
(positions, constraint forces, energy, ``qacc``) are those of the state *before* the step,
so ``sample()`` is one ``numpy.take`` of every recorded quantity's place in ``MjData``'s memory
(the state, the kinematics, the time/energy/warning counters, the equality rows' forces) and
each row's derived quantities are taken from the next sample: no MuJoCo call per step
(``MujocoRecorder.step``, which ``simulate mujoco`` uses, also leaves out the Python call:
``mj_step`` and the copy run in compiled code). RK4 leaves its last stage's quantities, and a loop
that does not sample after every single step cannot be paired that way: those record the
integration state per sample and recompute each row with ``mj_forward`` when written
(exact, several times dearer).
"""

from __future__ import annotations

import functools
import inspect
import itertools
import keyword
import math
import operator
import re
from pathlib import Path

import numpy as np

from simulate.errors import UsageError
from simulate.log import ClosesOnExit

EXTRA = "driftlab[mujoco]"
BLOCK_ROWS = 4096
BAD_STATE_WARNINGS = ("mjWARN_BADQPOS", "mjWARN_BADQVEL", "mjWARN_BADQACC")
_RESERVED = {"t", "pi", "E"}  # names the formulas already mean something by


def import_mujoco():
    """``mujoco``, or a one-line ``UsageError`` naming the extra that installs it."""
    try:
        import mujoco
    except ImportError:
        raise UsageError(f"MuJoCo is not installed: pip install '{EXTRA}' (or pip install mujoco)") from None
    return mujoco


def load_model(path):
    """The ``MjModel`` of an MJCF file; a missing file or MuJoCo's complaint as one line."""
    mujoco = import_mujoco()
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"{str(path)!r}: no such file")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as error:
        raise UsageError(f"{str(path)!r}: {' '.join(str(error).split())}") from None


INTEGRATORS = {"Euler": "mjINT_EULER", "RK4": "mjINT_RK4", "implicit": "mjINT_IMPLICIT",
               "implicitfast": "mjINT_IMPLICITFAST"}  # MJCF's names -> mjtIntegrator


def integrator_name(model) -> str:
    value = import_mujoco().mjtIntegrator(model.opt.integrator).name
    return next(name for name, enum in INTEGRATORS.items() if enum == value)


class _Names:
    """Field names from MuJoCo's names: identifiers for the formulas, unique, stable (an
    unnamed object is ``<kind><index>``; a clash gets ``_2``, ``_3``... in model order)."""

    def __init__(self):
        from analyze.expressions import FUNCTIONS

        self.taken = set(_RESERVED) | set(FUNCTIONS)

    def __call__(self, text: str) -> str:
        name = re.sub(r"\W", "_", text) or "_"
        if name[0].isdigit() or keyword.iskeyword(name):
            name = f"_{name}"
        unique, n = name, 1
        while unique in self.taken:
            n += 1
            unique = f"{name}_{n}"
        self.taken.add(unique)
        return unique


def _object_name(mujoco, model, kind, index: int, prefix: str) -> str:
    return mujoco.mj_id2name(model, kind, index) or f"{prefix}{index}"


def _num(value: float) -> str:
    return repr(float(value))


def _quat_mul(a: list[str], b: list[str]) -> list[str]:
    """The Hamilton product (w, x, y, z) of two quaternions given as formulas (mju_mulQuat)."""
    (aw, ax, ay, az), (bw, bx, by, bz) = a, b
    terms = [((aw, bw, 1), (ax, bx, -1), (ay, by, -1), (az, bz, -1)),
             ((aw, bx, 1), (ax, bw, 1), (ay, bz, 1), (az, by, -1)),
             ((aw, by, 1), (ax, bz, -1), (ay, bw, 1), (az, bx, 1)),
             ((aw, bz, 1), (ax, by, 1), (ay, bx, -1), (az, bw, 1))]
    return [_sum(_product(p, q, sign) for p, q, sign in row) for row in terms]


def _product(p: str, q: str, sign: int) -> str | None:
    if p == "0" or q == "0":
        return None
    if p == "1" or q == "1":
        factor = q if p == "1" else p
        return factor if sign > 0 else f"-({factor})"
    return f"({p})*({q})" if sign > 0 else f"-({p})*({q})"


def _sum(parts) -> str:
    parts = [p for p in parts if p is not None]
    return " + ".join(parts) if parts else "0"


def _constant_quat(values) -> list[str]:
    return [{1.0: "1", 0.0: "0"}.get(float(v), _num(v)) for v in values]


def _rotate(q: list[str], a) -> list[str]:
    """R(q) a for a constant vector a, with MuJoCo's quat2Mat (q of unit norm)."""
    w, x, y, z = (f"({e})" for e in q)
    rows = [(f"{w}**2 + {x}**2 - {y}**2 - {z}**2", f"2*({x}*{y} - {w}*{z})", f"2*({x}*{z} + {w}*{y})"),
            (f"2*({x}*{y} + {w}*{z})", f"{w}**2 - {x}**2 + {y}**2 - {z}**2", f"2*({y}*{z} - {w}*{x})"),
            (f"2*({x}*{z} - {w}*{y})", f"2*({y}*{z} + {w}*{x})", f"{w}**2 - {x}**2 - {y}**2 + {z}**2")]
    return [_sum(f"({m})*{_num(c)}" if c != 1 else f"({m})" for m, c in zip(row, a) if c != 0) for row in rows]


class Layout:
    """What a model's recording holds, and where each field comes from in ``MjData``."""

    def __init__(self, model, name: str | None = None, mechanism: str | None = None):
        mujoco = self.mujoco = import_mujoco()
        self.model = m = model
        names = _Names()
        obj = mujoco.mjtObj
        self.name = name or (bytes(m.names).split(b"\0")[0].decode() or "mujoco-model")
        self.mechanism = mechanism or self.name
        coordinates, velocities = {}, {}
        self.norm_residuals = []
        free, ball, slide = (int(mujoco.mjtJoint.mjJNT_FREE), int(mujoco.mjtJoint.mjJNT_BALL),
                             int(mujoco.mjtJoint.mjJNT_SLIDE))
        self.joint_coordinate = {}
        for j in range(m.njnt):
            joint = _object_name(mujoco, m, obj.mjOBJ_JOINT, j, "joint")
            kind = int(m.jnt_type[j])
            if kind == free:
                parts = ([(f"{joint}_{a}", "m") for a in "xyz"] + [(f"{joint}_q{a}", "1") for a in "wxyz"],
                         [(f"{joint}_v{a}", "m/s") for a in "xyz"] + [(f"{joint}_w{a}", "rad/s") for a in "xyz"])
            elif kind == ball:
                parts = ([(f"{joint}_q{a}", "1") for a in "wxyz"], [(f"{joint}_w{a}", "rad/s") for a in "xyz"])
            else:
                unit = "m" if kind == slide else "rad"
                parts = ([(joint, unit)], [(f"{joint}_dot", f"{unit}/s")])
            q_names = [names(n) for n, _ in parts[0]]
            coordinates |= {n: unit for n, (_, unit) in zip(q_names, parts[0])}
            velocities |= {names(n): unit for n, unit in parts[1]}
            self.joint_coordinate[j] = q_names[0]
            if kind in (free, ball):
                quat = q_names[-4:]
                self.norm_residuals.append((names(f"{joint}_quat_norm"), " + ".join(f"{e}**2" for e in quat) + " - 1",
                                            "1", "norm"))
        self.coordinates, self.velocities = coordinates, velocities

        # measured: every body's and site's world position (the geometry and the residuals),
        # the world quaternions and tendon lengths the equalities need, the energy
        self.measured: dict[str, str] = {}
        self.sources: list[tuple[str, int, int]] = []  # (MjData field, object index, component)
        self.body_point, self.site_point = {}, {}
        points = self.point_names = _Names()  # the drawing's points: a namespace of their own
        points("world")
        self.point_of = {}
        for b in range(1, m.nbody):
            base = _object_name(mujoco, m, obj.mjOBJ_BODY, b, "body")
            self.body_point[b] = self._measure_vector(names, base, "xpos", b)
            self.point_of[("body", b)] = points(base)
        for s in range(m.nsite):
            base = _object_name(mujoco, m, obj.mjOBJ_SITE, s, "site")
            if m.site_bodyid[s] == 0:  # on the world body: where the model puts it, for good
                self.site_point[s] = [_num(c) for c in m.site_pos[s]]
            else:
                self.site_point[s] = self._measure_vector(names, base, "site_xpos", s)
            self.point_of[("site", s)] = points(base)
        self._body_quat, self._tendon_length, self._vertex_point = {}, {}, {}
        self.residuals, self.reactions, self.anchors = [], {}, []
        self.flex_links: list[tuple[str, str, str]] = []  # (name, point, point): a flex equality's edges
        self.equality_rows: list[int] = []  # efc rows of each equality while it is active
        for e in range(m.neq):
            self._equality(names, e)
        self.residuals += self.norm_residuals
        self.energy = bool(m.opt.enableflags & int(mujoco.mjtEnableBit.mjENBL_ENERGY))
        self.extras = []
        if self.energy:
            for k, part in enumerate(("potential", "kinetic")):
                field = names(f"{part}_energy")
                self.measured[field] = "J"
                self.sources.append(("energy", 0, k))
            self.extras.append((names("energy"), f"{list(self.measured)[-2]} + {list(self.measured)[-1]}", "J",
                                self._conservative()))

    def _measure_vector(self, names, base: str, field: str, index: int) -> list[str]:
        point = []
        for k, axis in enumerate("xyz"):
            name = names(f"{base}_{axis}")
            self.measured[name] = "m"
            self.sources.append((field, index, k))
            point.append(name)
        return point

    def _quat_of_body(self, names, body: int) -> list[str]:
        """The world quaternion (xquat) of ``body`` as measured fields (constant for the world)."""
        if body == 0:
            return ["1", "0", "0", "0"]
        if body not in self._body_quat:
            base = _object_name(self.mujoco, self.model, self.mujoco.mjtObj.mjOBJ_BODY, body, "body")
            quat = []
            for k, part in enumerate("wxyz"):
                name = names(f"{base}_q{part}")
                self.measured[name] = "1"
                self.sources.append(("xquat", body, k))
                quat.append(name)
            self._body_quat[body] = quat
        return self._body_quat[body]

    def _position_of_body(self, body: int) -> list[str]:
        return ["0", "0", "0"] if body == 0 else self.body_point[body]

    def _length_of_tendon(self, names, tendon: int) -> str:
        if tendon not in self._tendon_length:
            name = names(f"{_object_name(self.mujoco, self.model, self.mujoco.mjtObj.mjOBJ_TENDON, tendon, 'tendon')}_length")
            self.measured[name] = "m"
            self.sources.append(("ten_length", tendon, 0))
            self._tendon_length[tendon] = name
        return self._tendon_length[tendon]

    def _point_of_vertex(self, names, flex: str, vertex: int, local: int) -> str:
        """A flex vertex's world position (flexvert_xpos) as measured fields: its point's name."""
        if vertex not in self._vertex_point:
            xyz = self._measure_vector(names, f"{flex}_v{local}", "flexvert_xpos", vertex)
            self._vertex_point[vertex] = (self.point_names(f"{flex}_v{local}"), xyz)
        return self._vertex_point[vertex][0]

    def _equality(self, names, e: int) -> None:
        """Equality ``e``'s residual formulas and reaction rows, as mj_instantiateEquality computes
        them; each component times the equality's activity (``<eq>_active``, MuJoCo's
        ``eq_active``): an equality switched off holds nothing, so its gap is not drift."""
        mujoco, m = self.mujoco, self.model
        eq = mujoco.mjtEq
        kind, data = eq(int(m.eq_type[e])), m.eq_data[e]
        label = _object_name(mujoco, m, mujoco.mjtObj.mjOBJ_EQUALITY, e, "equality")
        id1, id2 = int(m.eq_obj1id[e]), int(m.eq_obj2id[e])
        sites = int(m.eq_objtype[e]) == int(mujoco.mjtObj.mjOBJ_SITE)
        if kind in (eq.mjEQ_CONNECT, eq.mjEQ_WELD):
            if sites:
                p1, p2 = self.site_point[id1], self.site_point[id2]
            else:  # the anchors in the bodies' frames: connect data[0:3], data[3:6]; weld the reverse
                a1, a2 = (data[0:3], data[3:6]) if kind == eq.mjEQ_CONNECT else (data[3:6], data[0:3])
                p1 = [f"{x} + {r}" for x, r in zip(self._position_of_body(id1), _rotate(self._quat_of_body(names, id1), a1))]
                p2 = [f"{x} + {r}" for x, r in zip(self._position_of_body(id2), _rotate(self._quat_of_body(names, id2), a2))]
            self.anchors.append((label, p1, p2))
            parts = [(names(f"{label}_{axis}"), f"{x1} - ({x2})", "m", "position") for axis, x1, x2 in zip("xyz", p1, p2)]
            forces = [(f"{label}_f{axis}", "N") for axis in "xyz"]
            if kind == eq.mjEQ_WELD:
                if sites:
                    b1, b2 = int(m.site_bodyid[id1]), int(m.site_bodyid[id2])
                    q1 = _quat_mul(self._quat_of_body(names, b1), _constant_quat(m.site_quat[id1]))
                    q2 = _quat_mul(self._quat_of_body(names, b2), _constant_quat(m.site_quat[id2]))
                else:
                    q1 = _quat_mul(self._quat_of_body(names, id1), _constant_quat(data[6:10]))
                    q2 = self._quat_of_body(names, id2)
                conjugate = [q2[0]] + [f"-({c})" if c != "0" else "0" for c in q2[1:]]
                error = _quat_mul(conjugate, q1)  # neg(q2) * q1 * relpose: its vector part, times torquescale
                scale = float(data[10])
                parts += [(names(f"{label}_r{axis}"), f"{_num(scale)}*({c})" if scale != 1 else c, "1", "position")
                          for axis, c in zip("xyz", error[1:])]
                forces += [(f"{label}_t{axis}", "N m") for axis in "xyz"]
        elif kind in (eq.mjEQ_JOINT, eq.mjEQ_TENDON):
            if kind == eq.mjEQ_JOINT:
                value = lambda i: self.joint_coordinate[i]  # noqa: E731
                ref = lambda i: m.qpos0[m.jnt_qposadr[i]]  # noqa: E731
                unit = "m" if int(m.jnt_type[id1]) == int(mujoco.mjtJoint.mjJNT_SLIDE) else "rad"
            else:
                value = lambda i: self._length_of_tendon(names, i)  # noqa: E731
                ref = lambda i: m.tendon_length0[i]  # noqa: E731
                unit = "m"
            formula = f"{value(id1)} - {_num(ref(id1))} - {_num(data[0])}"
            if id2 >= 0:
                dif = f"({value(id2)} - {_num(ref(id2))})"
                formula += " - (" + " + ".join(f"{_num(data[k])}*{dif}**{k}" for k in range(1, 5)) + ")"
            parts = [(names(label), formula, unit, "position")]
            forces = [(f"{label}_f", "N m" if unit == "rad" else "N")]
        elif kind == eq.mjEQ_FLEX:
            # a row per edge that is not rigid, the edge's length minus its rest length (efc_pos);
            # the length from the two vertices' world positions, as mj_flex computes it
            flex = _object_name(mujoco, m, mujoco.mjtObj.mjOBJ_FLEX, id1, "flex")
            first, vertex0 = int(m.flex_edgeadr[id1]), int(m.flex_vertadr[id1])
            parts, forces = [], []
            for k in range(int(m.flex_edgenum[id1])):
                if m.flexedge_rigid[first + k]:
                    continue
                va, vb = (vertex0 + int(v) for v in m.flex_edge[first + k])
                a, b = (self._point_of_vertex(names, flex, v, v - vertex0) for v in (va, vb))
                length = " + ".join(f"({p} - {q})**2" for p, q in zip(self._vertex_point[va][1], self._vertex_point[vb][1]))
                parts.append((names(f"{label}_e{k}"), f"sqrt({length}) - {_num(m.flexedge_length0[first + k])}", "m",
                              "position"))
                forces.append((f"{label}_f{k}", "N"))
                self.flex_links.append((f"{label}_e{k}", a, b))
        else:
            raise UsageError(f"equality {label!r}: {kind.name} equalities are not recorded (connect, weld, "
                             "joint, tendon and flex are)")
        active = names(f"{label}_active")
        self.measured[active] = "1"
        self.sources.append(("eq_active", e, 0))
        self.residuals += [(name, f"{active}*({formula})", unit, level) for name, formula, unit, level in parts]
        self.reactions |= {names(f): unit for f, unit in forces}  # 0 while the equality is off
        self.equality_rows.append(len(forces))

    def _conservative(self) -> bool:
        """Whether the ideal model conserves its energy: nothing dissipates or drives it."""
        m, mujoco = self.model, self.mujoco
        contacts = not (m.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)) and (
            m.npair > 0 or m.nflex > 0 or bool(np.any(m.geom_contype) and np.any(m.geom_conaffinity)))
        return not (contacts or m.nu or np.any(m.dof_damping) or np.any(m.dof_frictionloss) or np.any(m.jnt_limited)
                    or np.any(m.tendon_damping) or np.any(m.tendon_limited) or m.opt.viscosity or m.opt.density
                    or np.any(m.body_gravcomp) or (m.nflex and (np.any(m.flex_damping) or np.any(m.flex_edgedamping))))

    def description(self):
        from simulate.log import Description

        points = {"world": ["0", "0", "0"]}
        links = []
        m = self.model
        def point(body: int) -> str:
            return "world" if body == 0 else self.point_of[("body", body)]

        for b, xyz in self.body_point.items():  # links parent to child
            points[point(b)] = xyz
            links.append((f"{point(b)}_link", point(int(m.body_parentid[b])), point(b)))
        for s, xyz in self.site_point.items():  # and each body to its sites
            name = self.point_of[("site", s)]
            points[name] = xyz
            links.append((f"{name}_link", point(int(m.site_bodyid[s])), name))
        for vertex_name, xyz in self._vertex_point.values():  # a flex equality's vertices and edges
            points[vertex_name] = xyz
        links += self.flex_links
        trails = []
        for label, p1, p2 in self.anchors:
            first, second = self.point_names(f"{label}_anchor1"), self.point_names(f"{label}_anchor2")
            points[first], points[second] = p1, p2
            links.append((f"{label}_gap", first, second))
            trails.append(first)
        geometry = {"points": points, "links": links, "bodies": [point(b) for b in self.body_point],
                    "trails": trails, "size": _num(max(m.stat.extent, 1e-9))}
        return Description(name=self.name, summary=f"MuJoCo model {self.name}: {m.nq} qpos, {m.nv} qvel, {m.neq} "
                           "equalities", mechanism=self.mechanism, coordinates=self.coordinates,
                           velocities=self.velocities, measured=self.measured, reactions=self.reactions,
                           residuals=self.residuals, extras=self.extras, geometry=geometry)

    def simulator(self):
        from simulate.log import Simulator

        m, mujoco = self.model, self.mujoco
        settings = {"solver": mujoco.mjtSolver(m.opt.solver).name.removeprefix("mjSOL_"),
                    "iterations": int(m.opt.iterations), "tolerance": float(m.opt.tolerance)}
        if m.neq:
            refs = {" ".join(f"{v:g}" for v in m.eq_solref[e]) for e in range(m.neq)}
            imps = {" ".join(f"{v:g}" for v in m.eq_solimp[e]) for e in range(m.neq)}
            settings["solref"] = refs.pop() if len(refs) == 1 else "mixed"
            settings["solimp"] = imps.pop() if len(imps) == 1 else "mixed"
            for e in range(m.neq if "mixed" in (settings["solref"], settings["solimp"]) else 0):
                label = re.sub(r"\W", "_", _object_name(mujoco, m, mujoco.mjtObj.mjOBJ_EQUALITY, e, "equality"))
                settings[f"solref_{label}"] = " ".join(f"{v:g}" for v in m.eq_solref[e])
                settings[f"solimp_{label}"] = " ".join(f"{v:g}" for v in m.eq_solimp[e])
        return Simulator(name="mujoco", version=mujoco.__version__, integrator=integrator_name(m),
                         timestep=float(m.opt.timestep), settings=settings)


class _Memory:
    """One ``MjData``'s recorded quantities as positions in a float64 view of its memory, so
    that a sample is one ``take``: the state and derived fields of its buffer, the struct's
    time, energy and warning counters (``mjWarningStat``: two ints in 8 bytes, kept as bits)
    and, when they stay put, the equality rows of ``efc_force`` in its arena."""

    def __init__(self, mujoco, model, data, layout: Layout, efc_rows: int, efc_address: int | None):
        self.data = data
        pieces = {name: getattr(data, name) for name in ("qpos", "qvel", "qacc_warmstart", "qacc")}
        width = {"xpos": 3, "site_xpos": 3, "xquat": 4, "ten_length": 1, "flexvert_xpos": 3}
        addresses: dict[str, list[int]] = {name: [a.ctypes.data + 8 * k for k in range(a.size)]
                                           for name, a in pieces.items()}
        addresses["measured"] = [getattr(data, field).ctypes.data + 8 * (width[field] * index + k)
                                 for field, index, k in layout.sources if field not in ("energy", "eq_active")]
        energy = data.energy.ctypes.data  # mjData: mjtNum time; mjtNum energy[2]: adjacent
        addresses["time"] = [energy - 8]
        addresses["energy"] = [energy + 8 * k for field, _, k in layout.sources if field == "energy"]
        warnings = data.warning.lastinfo.ctypes.data  # mjWarningStat {int lastinfo; int number}
        addresses["warnings"] = [warnings + 8 * k for k in range(len(data.warning.number))]
        active = data.eq_active.ctypes.data
        addresses["eq_active"] = [active + 8 * k for k in range(-(-model.neq // 8))]
        if efc_address is not None:
            addresses["efc"] = [efc_address + 8 * k for k in range(efc_rows)]
        flat = [a for values in addresses.values() for a in values]
        if any(a % 8 for a in flat) or data.warning.number.strides[0] != 8:
            raise RuntimeError("MuJoCo's mjData is not laid out as this recorder reads it")
        base = min(flat)
        self.memory = np.asarray(_Raw(base, (max(flat) - base) // 8 + 1))  # a view: nothing is copied
        self.index = np.array([(a - base) // 8 for a in flat], dtype=np.intp)
        self.segments, start = {}, 0
        for name, values in addresses.items():
            self.segments[name] = slice(start, start + len(values))
            start += len(values)
        self.width = start
        self.efc_in_row = efc_address is not None


class _Raw:
    """Memory at ``address`` seen by numpy as ``count`` doubles, through the array interface."""

    def __init__(self, address: int, count: int):
        self.__array_interface__ = {"data": (address, True), "shape": (count,), "typestr": "<f8", "version": 3}


class MujocoRecorder(ClosesOnExit):
    """Records a loop you drive: construct it (the current state is the first sample), call
    ``sample()`` after every ``mj_step``, then ``close()`` (or use it as a context manager).
    ``every_step=False`` (or an RK4 model) records any loop: ``sample()`` whenever you like,
    each row recomputed with ``mj_forward`` when written. ``scene``: also the Foxglove scene
    channel (docs/foxglove.md); ``compression="none"``: chunks written as they are (docs/mujoco.md:
    what it saves). A state MuJoCo finds bad (its
    BADQACC/BADQPOS/BADQVEL warnings, a non-finite state) ends the recording: it is written
    with status failed; ``status`` and ``reason`` say so and later samples are ignored."""

    def __init__(self, model, data, path, *, overwrite: bool = False, name: str | None = None,
                 mechanism: str | None = None, every_step: bool = True, settings: dict | None = None,
                 scene: bool = False, compression: str = "zstd"):
        from simulate.log import Simulator, open_recording
        from simulate.recording import BLOCKS_IN_FLIGHT

        mujoco = self.mujoco = import_mujoco()
        self.model, self.data = model, data
        self.layout = layout = Layout(model, name=name, mechanism=mechanism)
        simulator = layout.simulator()
        if settings:
            simulator = Simulator(simulator.name, simulator.version, simulator.integrator, simulator.timestep,
                                  {**simulator.settings, **settings})
        self._scratch = mujoco.MjData(model)  # for the last row's forward and the exact path
        self._fast = every_step and int(model.opt.integrator) != int(mujoco.mjtIntegrator.mjINT_RK4)
        # the equalities active now: their efc rows are read at each sample; a row recorded while
        # another set is active has its equality forces recomputed when written (_forces_of)
        self._active0 = np.array(data.eq_active, dtype=np.uint8)
        self._eq_rows = np.array(layout.equality_rows, dtype=int)
        self._eq_start = np.concatenate([[0], np.cumsum(self._eq_rows)]).astype(int)
        self._rows = int(self._eq_rows[self._active0 == 1].sum()) if model.neq else 0
        self._columns_now = np.array([c for e in range(model.neq) if self._active0[e]
                                      for c in range(self._eq_start[e], self._eq_start[e + 1])], dtype=int)
        # the measured columns, in the description's order, of [taken, activities, energies]
        kinds = [field for field, _, _ in layout.sources]
        taken = [i for i, f in enumerate(kinds) if f not in ("eq_active", "energy")]
        order = taken + [i for i, f in enumerate(kinds) if f == "eq_active"] + [i for i, f in enumerate(kinds) if f == "energy"]
        self._measured_order = None if order == sorted(order) else np.argsort(order)
        self._ones = np.ones(model.nq + model.nv)  # the block's finite screen (_write)
        self._bad_warnings = [int(getattr(mujoco.mjtWarning, name)) for name in BAD_STATE_WARNINGS]
        efc_address = self._efc_layout()
        self._memory = _Memory(mujoco, model, data, layout, self._rows, efc_address)
        self._scratch_memory = _Memory(mujoco, model, self._scratch, layout, self._rows, None)
        self._check_layout()
        self._recording = open_recording(path, layout.description(), simulator=simulator, overwrite=overwrite,
                                         scene=scene, compression=compression)
        self.path = self._recording.path
        self.status, self.reason = "ok", ""
        self._closed = False
        self._warnings0 = np.array(data.warning.number)
        rows = BLOCK_ROWS + 1  # one more: the scratch forward of the last state
        # blocks filled in turn: one handed on is read on the chunk thread (its rows assembled
        # there) until BLOCKS_IN_FLIGHT more are, so it is filled again only after that
        self._blocks = [np.zeros((rows, self._memory.width)) for _ in range(BLOCKS_IN_FLIGHT + 1)]
        self._efcs = [np.zeros((rows, self._rows)) for _ in self._blocks]
        # the rows as views, made once a block is first filled by sample() (step() needs none)
        self._row_lists: list = [None] * len(self._blocks)
        self._efc_lists: list = [None] * len(self._blocks)
        self._stepping = False  # step() fills the blocks: the cursor counts rows, it holds no views
        self._efc_next = [None]
        self._use_block(0)
        self._spec = mujoco.mjtState.mjSTATE_INTEGRATION
        self._states = None if self._fast else np.empty((rows, mujoco.mj_stateSize(model, self._spec)))
        self._state_rows = None if self._fast else list(self._states)
        self._last_t = -math.inf
        self._take_from(self._memory, 0)  # the first sample: the state now
        self.samples = 0  # written
        self._next = [None]  # the next row's view: a cursor over the block, swapped at each flush
        self._restart(1)
        self.sample = self._sampler()

    # -- per step ----------------------------------------------------------------------------

    def sample(self) -> None:
        """After an mj_step: the state now (its derived quantities come with the next sample).
        Each recorder has its own ``sample`` (``_sampler``): ``rec.sample()`` calls it
        directly; this is for a call through the class."""
        vars(self)["sample"]()

    def _sampler(self):
        """``sample`` as a callable made of C-level parts where it can be: ``next`` of a ``map``
        that calls ``take`` into each row of the block in turn, the rows chained block after
        block by ``_cursors`` (which writes a full block): no Python frame per step, the
        frame and the look-ups being most of a closure's cost at a few microseconds a step
        (docs/mujoco.md). Otherwise a closure, positional arguments only."""
        take, index, following, full = self._memory.memory.take, self._memory.index, self._next, self._full
        self._cursor_source = self._cursors()  # started by the first sample()
        if self._fast and not (self._rows and not self._memory.efc_in_row):
            rows = itertools.chain.from_iterable(self._cursor_source)
            return functools.partial(next, map(take, itertools.repeat(index), itertools.repeat(None), rows,
                                               itertools.repeat("clip")))
        if not self._fast:
            get_state, model, data, spec = self.mujoco.mj_getState, self.model, self.data, self._spec

            def sample():
                try:
                    get_state(model, data, following[0](), spec)
                except StopIteration:
                    full()
                    get_state(model, data, following[0](), spec)
        else:  # the constraint rows move between steps: efc_force is read at each
            data, rows, efc = self.data, self._rows, self._efc_next

            def sample():
                try:
                    take(index, None, following[0](), "clip")
                except StopIteration:
                    full()
                    take(index, None, following[0](), "clip")
                forces = data.efc_force[:rows]
                efc[0]()[:len(forces)] = forces  # fewer while fewer equalities are on: recomputed when written
        return sample

    def step(self, count: int) -> bool:
        """``count`` ``mj_step`` calls, each sampled, in compiled code (``kernels.mujoco_steps``:
        no Python per step): what ``count`` rounds of ``mj_step`` and ``sample()`` record. False
        (nothing done) where it cannot: no numba or MuJoCo library found, a recorder that is
        not sampling every step, constraint rows that move, a recorder already sampled by
        ``sample()`` (whose rows run on a cursor of their own)."""
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            raise UsageError(f"MujocoRecorder.step({count!r}): the number of steps must be a whole number >= 0")
        address = compiled_step_address()
        if address is None or not self._fast or (self._rows and not self._memory.efc_in_row) \
                or inspect.getgeneratorstate(self._cursor_source) != inspect.GEN_CREATED:
            return False
        from simulate.kernels.mujoco_steps import steps

        if not self._stepping:  # from now on the rows are counted, not taken one by one
            self._stepping = True
            self._restart(self._n)
            self.sample = self._refuse_sample
        memory, model, data = self._memory, self.model._address, self.data._address
        while count > 0:
            start = self._n
            k = min(count, BLOCK_ROWS - start)
            steps(address, model, data, k, memory.memory, memory.index, self._block, start)
            self._restart(start + k)
            count -= k
            if start + k == BLOCK_ROWS:
                self._full()
        return True

    @staticmethod
    def _refuse_sample() -> None:
        raise UsageError("MujocoRecorder: sample() after step(): a recorder takes its samples from one or the other")

    def _cursors(self):
        """The block's free rows, then (once they are taken) the next block's, for ever: each
        time a block is full it is written (``_full``), which restarts ``_cursor``."""
        while True:
            yield self._cursor
            self._full()

    def _restart(self, start: int) -> None:
        """The cursor from row ``start`` to the block's last row."""
        if self._stepping:
            self._cursor = iter(range(start, BLOCK_ROWS))
            return
        k = self._block_index
        if self._row_lists[k] is None:
            self._row_lists[k], self._efc_lists[k] = list(self._blocks[k]), list(self._efcs[k])
        self._cursor = iter((self._row_lists[k] if self._fast else self._state_rows)[start:BLOCK_ROWS])
        self._next[0] = self._cursor.__next__
        self._efc_next[0] = iter(self._efc_lists[k][start:BLOCK_ROWS]).__next__

    @property
    def _n(self) -> int:
        """Rows filled."""
        return BLOCK_ROWS - operator.length_hint(self._cursor)

    def _full(self) -> None:
        if self.status == "ok":
            self._flush()
        else:
            self._restart(0)  # after a failure: samples go nowhere

    # -- writing -----------------------------------------------------------------------------

    def _take_from(self, memory: _Memory, i: int) -> None:
        memory.memory.take(memory.index, out=self._block[i], mode="clip")  # its derived quantities come later
        if self._states is not None:
            self.mujoco.mj_getState(self.model, memory.data, self._states[i], self._spec)

    def _forward(self, i: int) -> None:
        """Row ``i`` recomputed: its integration state through mj_forward on the scratch data."""
        mujoco = self.mujoco
        mujoco.mj_setState(self.model, self._scratch, self._states[i], self._spec)
        mujoco.mj_forward(self.model, self._scratch)
        self._take_scratch(i)

    def _take_scratch(self, i: int) -> None:
        memory = self._scratch_memory
        memory.memory.take(memory.index, out=self._block[i, :memory.width], mode="clip")
        if self._rows:
            forces = self._scratch.efc_force[:self._rows]
            self._efc[i, :len(forces)] = forces  # fewer while fewer equalities are on: recomputed when written

    def _flush(self, final: bool = False) -> None:
        n = self._n
        if not self._fast:
            for i in range(n):
                self._forward(i)
            count = self._write(slice(0, n), slice(0, n), scratch_last=False)
            self._restart(0)
        elif final:  # the last state's derived quantities: one forward on a copy of the data
            self._check_efc_address()
            self.mujoco.mj_copyData(self._scratch, self.model, self.data)
            self.mujoco.mj_forward(self.model, self._scratch)
            self._take_scratch(n)
            count = self._write(slice(0, n), slice(1, n + 1), scratch_last=True)
            self._restart(0)
        else:
            self._check_efc_address()
            count = self._write(slice(0, n - 1), slice(1, n), scratch_last=False)
            # the last state waits for its derived quantities, which the next step brings
            last_state, last_efc = self._block[n - 1], self._efc[n - 1]
            self._use_block(self._block_index + 1)
            self._block[0], self._efc[0] = last_state, last_efc
            self._restart(1 if self.status == "ok" else 0)
        self.samples += count
        if not self._fast:
            self._use_block(self._block_index + 1)
            self._restart(0)

    def _use_block(self, k: int) -> None:
        """Fill block ``k`` (of ``_blocks``, in turn) from now on: the last one handed on stays as it is."""
        self._block_index = k = k % len(self._blocks)
        self._block, self._efc = self._blocks[k], self._efcs[k]

    def _write(self, states: slice, derived: slice, scratch_last: bool) -> int:
        """Rows ``states`` with the derived quantities of rows ``derived``; stops at a failure."""
        seg = self._memory.segments
        now, then = self._block[states], self._block[derived]
        T, Q, V = now[:, seg["time"]][:, 0], now[:, seg["qpos"]], now[:, seg["qvel"]]
        neq = self.model.neq
        active = np.ascontiguousarray(then[:, seg["eq_active"]]).view(np.uint8)[:, :neq]  # (bytes, 8 to a double)
        # the measured columns as pieces copied straight into the rows (reordered: one array)
        measured = [then[:, seg["measured"]], active, then[:, seg["energy"]]]
        if self._measured_order is not None:
            measured = [np.concatenate(measured, axis=1)[:, self._measured_order]]
        if self._memory.efc_in_row:
            read = then[:, seg["efc"]]
            if scratch_last:
                read[-1] = self._efc[derived.stop - 1]
        else:
            read = self._efc[derived]
        qacc = then[:, seg["qacc"]]
        counts = then[:, seg["warnings"]].view(np.int32)[:, 1::2]  # (lastinfo, number) pairs
        warnings, warnings0 = counts[:, self._bad_warnings], self._warnings0[self._bad_warnings]
        # the usual block first, each test one pass without a per-row result: every value finite
        # (a row's sum is, by IEEE arithmetic, if its values are; an overflow only sends the block
        # row by row), time never going back (MuJoCo's autoreset after a bad state), no bad
        # warning counted; only a block that fails one is examined row by row
        if np.isfinite(now[:, seg["qpos"].start:seg["qvel"].stop] @ self._ones[:self.model.nq + self.model.nv]).all() \
                and np.isfinite(qacc @ self._ones[:self.model.nv]).all() and (T[:1] >= self._last_t).all() \
                and (T[1:] >= T[:-1]).all() and not (warnings > warnings0).any():
            failing = warned = None
        else:
            bad = ~(np.isfinite(Q).all(axis=1) & np.isfinite(V).all(axis=1) & np.isfinite(qacc).all(axis=1))
            bad |= T < np.concatenate([[self._last_t], T[:-1]])
            warned = (warnings > warnings0).any(axis=1)
            failing = bad | warned
        if self._fast:
            self._check_pairing(T, then[:, seg["time"]][:, 0], then, failing, scratch_last)
        failed = np.flatnonzero(failing) if failing is not None else ()
        n = int(failed[0]) if len(failed) else len(T)
        if len(failed):
            self._fail(float(T[n]), warnings[n] if warned[n] else None)
        forces = None
        if self._eq_start[-1] and n:  # every equality's columns, 0 while it is off
            same = (active[:n] == self._active0).all()  # the usual block: no row to examine
            switched = () if same else np.flatnonzero((active[:n] != self._active0).any(axis=1))
            if len(self._columns_now) == self._eq_start[-1] and not len(switched):
                forces = read[:n]  # every equality on, as at the start: the rows as read
            else:
                forces = np.zeros((n, self._eq_start[-1]))
                forces[:, self._columns_now] = read[:n]
                for i in switched:
                    forces[i] = self._forces_of(Q[i], V[i], then[i, seg["qacc"]], active[i])
        if n:  # checked here (finite, in time order) and shaped by the layout: append_block's checks are not repeated
            self._recording._append_checked(T[:n], [Q[:n], V[:n], *([] if forces is None else [forces]),
                                                    *(piece[:n] for piece in measured)])
            self._last_t = float(T[n - 1])
        return n

    def _forces_of(self, qpos, qvel, qacc, active) -> np.ndarray:
        """The equality forces of a state recorded while other equalities were on than at the
        start (its efc rows are not where they were read): MuJoCo's constraint rows of the state
        (mj_fwdPosition, mj_fwdVelocity on the scratch data) and the step's qacc give them as the
        solver's last update does, -D (J qacc - aref) for an equality row."""
        mujoco, m, scratch = self.mujoco, self.model, self._scratch
        scratch.qpos[:], scratch.qvel[:], scratch.eq_active[:] = qpos, qvel, active
        mujoco.mj_fwdPosition(m, scratch)
        mujoco.mj_fwdVelocity(m, scratch)
        on = np.flatnonzero(active)
        k = int(self._eq_rows[on].sum())
        if list(scratch.efc_id[:k]) != [e for e in on for _ in range(self._eq_rows[e])]:
            raise RuntimeError("MuJoCo's equality rows are not first in efc, in equality order")
        jac_qacc = np.empty(scratch.nefc)
        mujoco.mj_mulJacVec(m, scratch, jac_qacc, np.ascontiguousarray(qacc))
        forces = np.zeros(self._eq_start[-1])
        forces[[c for e in on for c in range(self._eq_start[e], self._eq_start[e + 1])]] = \
            -scratch.efc_D[:k] * (jac_qacc[:k] - scratch.efc_aref[:k])
        return forces

    def _check_pairing(self, T, next_t, then, failing, scratch_last: bool) -> None:
        """A row's derived quantities are its successor's only if one mj_step came between them:
        the time advanced by one timestep, and qacc is still the one the step integrated with
        (mj_step leaves it in qacc_warmstart; an mj_forward since would have replaced qacc)."""
        h = self.model.opt.timestep
        seg = self._memory.segments
        qacc, warmstart = then[:, seg["qacc"]], then[:, seg["qacc_warmstart"]]
        if (next_t == T + h).all() and qacc.shape[1] and np.array_equal(  # (bit for bit, as integers: NaN too)
                qacc.view(np.int64), warmstart.view(np.int64)):
            return  # every row paired (the usual block): one pass each, no per-row result
        paired = (next_t == T + h) & (qacc == warmstart).all(axis=1)
        if scratch_last:
            paired[-1] = True
        if failing is None:
            failing = np.zeros(len(T), dtype=bool)
        wrong = np.flatnonzero(~paired & ~failing)
        if len(wrong) and not failing[:wrong[0] + 1].any():
            i = int(wrong[0])
            raise UsageError(f"MujocoRecorder: sample() must follow every single mj_step (t went from {T[i]!r} to "
                             f"{next_t[i]!r} s, timestep {h!r}, or MuJoCo was called in between); for any other loop "
                             "pass every_step=False")

    def _fail(self, t: float, warnings) -> None:
        mujoco = self.mujoco
        if warnings is not None:
            kinds = [k for k, count in zip(self._bad_warnings, warnings) if count > self._warnings0[k]]
            what = "; ".join(mujoco.mju_warningText(k, int(self.data.warning.lastinfo[k])) for k in kinds)
        else:
            what = "its state or acceleration is not finite, or it was reset"
        self.fail(f"MuJoCo diverged at t = {t:.6g} s: {' '.join(what.split())}")

    def fail(self, reason: str) -> None:
        """Mark the run failed (``reason`` recorded); the samples so far are written."""
        self.status, self.reason = "failed", str(reason)
        self._recording.fail(self.reason)

    def close(self) -> None:
        """Write the remaining rows and the file (whole: see simulate/log.py)."""
        if self._closed:
            return
        self._closed = True
        try:
            if self.status == "ok" and self._n:  # (a failed run's later samples are not written)
                self._flush(final=True)
            steps = max(self.samples - 1, 0)
            stages = 4 if int(self.model.opt.integrator) == int(self.mujoco.mjtIntegrator.mjINT_RK4) else 1
            self._recording.stats.update({"steps": float(steps), "nfev": float(steps * stages)})
            self._recording.close()
            self.path = self._recording.path
        except BaseException:
            self._recording.abort()
            raise

    def abort(self) -> None:
        self._closed = True
        self._recording.abort()

    # -- set up --------------------------------------------------------------------------------

    def _check_layout(self) -> None:
        """What the memory positions read is checked on the scratch data, not the user's."""
        scratch, memory = self._scratch, self._scratch_memory
        scratch.time = 12345.678
        row = memory.memory.take(memory.index)
        if row[memory.segments["time"]][0] != 12345.678 or not np.array_equal(row[memory.segments["qpos"]], scratch.qpos):
            raise RuntimeError("MuJoCo's mjData is not laid out as this recorder reads it (time, qpos)")
        if {k: v for k, v in memory.segments.items() if k != "efc"} != \
                {k: v for k, v in self._memory.segments.items() if k != "efc"}:
            raise RuntimeError("two MjData of one model are laid out differently")
        scratch.time = 0.0

    def _efc_layout(self) -> int | None:
        """The equality rows come first in efc, in equality order (mj_instantiateEquality): checked
        once at the start. Where no other row can appear (no contacts, limits, friction loss) the
        arena does not move them between steps: their address, read with the rest in one take
        (and checked when written); otherwise ``efc_force`` is read at each sample."""
        mujoco, m = self.mujoco, self.model
        mujoco.mj_copyData(self._scratch, m, self.data)
        mujoco.mj_forward(m, self._scratch)
        if not self._rows:
            return None
        ids, types = self._scratch.efc_id[:self._rows], self._scratch.efc_type[:self._rows]
        expected = [e for e in range(m.neq) if self._active0[e] for _ in range(self._eq_rows[e])]
        if len(ids) < self._rows or list(ids) != expected or np.any(types != int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)):
            raise UsageError("MuJoCo recording: an equality has no constraint rows (it moves no degree of freedom)")
        other = (m.njnt and np.any(m.jnt_limited)) or np.any(m.tendon_limited) or np.any(m.dof_frictionloss) \
            or np.any(m.tendon_frictionloss) or not (m.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CONTACT)) and (
                m.npair > 0 or m.nflex > 0 or bool(np.any(m.geom_contype) and np.any(m.geom_conaffinity)))
        if other or not self._fast:
            return None
        if len(self.data.efc_force) < self._rows:  # never stepped: a forward (derived quantities only)
            mujoco.mj_forward(m, self.data)
        self._efc_address = self.data.efc_force.ctypes.data
        return self._efc_address

    def _check_efc_address(self) -> None:
        if self._memory.efc_in_row and self.data.efc_force.ctypes.data != self._efc_address \
                and np.array_equal(self.data.eq_active, self._active0):  # (another set has rows elsewhere)
            raise RuntimeError("MuJoCo moved its constraint rows during the run; record with every_step=False")


def record_steps(model, path, duration: float, *, overwrite: bool = False, scene: bool = False,
                 compiled: bool = True) -> MujocoRecorder:
    """Record ``duration`` seconds of ``model`` from its default state (``mj_resetData``), every
    ``mj_step`` a sample (``scene``: the Foxglove scene channel too); the closed recorder (its
    ``status``, ``reason``, ``path``, ``samples``). The steps are taken in compiled code where
    the recorder can (``MujocoRecorder.step``; ``compiled=False``: always a Python loop)."""
    mujoco = import_mujoco()
    steps = round(duration / model.opt.timestep)
    data = mujoco.MjData(model)
    step = mujoco.mj_step
    mujoco.set_mju_user_warning(lambda text: None)  # a warning is the reason of a failed run, said by the caller
    with MujocoRecorder(model, data, path, overwrite=overwrite, scene=scene) as recorder:
        done = 0
        while done < steps and recorder.status == "ok":  # a diverged run is seen at a block's end
            count = min(BLOCK_ROWS, steps - done)
            if not (compiled and recorder.step(count)):
                for _ in range(count):
                    step(model, data)
                    recorder.sample()
            done += count
    return recorder


def compiled_step_address() -> int | None:
    """The address of ``mj_step`` in the library the ``mujoco`` package loaded, for
    ``kernels.mujoco_steps`` (which takes the structs' ``_address``, the bindings' own, tested in
    their ``bindings_test``); None where numba or that library is not found, or where three
    steps through it are not ``mujoco.mj_step``'s to the bit (checked once per process)."""
    if "address" not in _COMPILED:
        _COMPILED["address"] = _find_step_address()
    return _COMPILED["address"]


_COMPILED: dict = {}


def _find_step_address() -> int | None:
    import ctypes
    import glob
    import os

    from simulate.backends import installed

    mujoco = import_mujoco()
    if not installed("numba"):
        return None
    folder = os.path.dirname(mujoco.__file__)
    found = [p for pattern in ("libmujoco.so*", "libmujoco*.dylib", "mujoco.dll")
             for p in sorted(glob.glob(os.path.join(folder, pattern)))]
    if not found:
        return None
    try:  # (loaded already by the package's extension: this is the same library, not a second copy)
        address = ctypes.cast(ctypes.CDLL(found[0]).mj_step, ctypes.c_void_p).value
        from simulate.kernels.mujoco_steps import steps
    except (OSError, AttributeError, ImportError):
        return None
    model = mujoco.MjModel.from_xml_string(_PROBE)
    ours, theirs = mujoco.MjData(model), mujoco.MjData(model)
    theirs.qvel[:] = ours.qvel[:] = (0.3, -0.2, 0.7, 0.1, 0.5, -0.4)
    memory = np.zeros(1)
    memory.flags.writeable = False  # as the recorder's view of mjData is (one compiled signature)
    steps(address, model._address, ours._address, 3, memory, np.zeros(1, dtype=np.intp), np.zeros((3, 1)), 0)
    mujoco.mj_step(model, theirs, nstep=3)
    same = all(np.array_equal(getattr(ours, name), getattr(theirs, name)) for name in ("qpos", "qvel", "qacc", "time"))
    return address if same else None


# one step of this (a free body, spinning and falling) through the compiled call must be mujoco.mj_step's
_PROBE = "<mujoco><worldbody><body><freejoint/><geom size='0.1 0.2 0.3' type='box'/></body></worldbody></mujoco>"


def command(args) -> int:
    """``simulate mujoco MODEL.xml [--duration --timestep --integrator --out --overwrite --scene]``."""
    import sys

    from simulate.errors import positive_number
    from simulate.study import RECORDINGS_DIR

    duration = positive_number("--duration", args.duration, (0.0, 1e7))
    model = load_model(args.model)
    mujoco = import_mujoco()
    if args.timestep is not None:
        model.opt.timestep = positive_number("--timestep", args.timestep, (0.0, 1.0))
    if args.integrator is not None:
        model.opt.integrator = int(getattr(mujoco.mjtIntegrator, INTEGRATORS[args.integrator]))
    path = args.out or Path(RECORDINGS_DIR) / f"{args.model.stem}-mujoco.mcap"
    if path.exists() and not args.overwrite:
        raise UsageError(f"{path} exists: give --overwrite to replace it, or another --out")
    recorder = record_steps(model, path, duration, overwrite=args.overwrite, scene=args.scene)
    if recorder.status != "ok":
        print(f"simulate: {recorder.reason} (recorded in {recorder.path}, status {recorder.status!r})", file=sys.stderr)
        return 3
    print(f"recorded {recorder.path}: {recorder.samples - 1} MuJoCo steps")
    return 0
