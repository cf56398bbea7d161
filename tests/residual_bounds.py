"""The documented bounds on each formulation's residuals: ONE table, asserted by
tests/test_residual_bounds.py and shown in docs/formulations.md (a test checks the two match).

Each row: a model, a formulation, a residual, the tolerances it is run at (atol = rtol x
1e-3) on the model's horizon T, the bound on max |r| over the run (an expression in rtol
and T), the growth it must show, and why.

Where the bounds come from. A tolerance-controlled integrator keeps each step's local
error below ~rtol |y|; on these non-chaotic systems the errors add up at most linearly,
so the global state error is at most K rtol T max|y| (tests/test_formulations.py: K = 50 /s
for scipy's Runge-Kutta methods, 500 /s for IDA). A residual that the formulation does
not impose is a function r(y) that is zero on the exact solution, so it is at most
|grad r| times that error:
- pendulum, phi = x²+y²−l²: |grad phi| = 2l = 2, max|y| = 1 (l = V0 = 1): 2 K rtol T;
- pendulum, x vx + y vy: |grad| = sqrt(l² + v²) <= 1.5 (v <= V0 = 1): 1.5 K rtol T;
- pendulum, energy: |grad E| = m sqrt(v² + g²) <= 10: 10 K rtol T;
- vehicle, each wheel-axle residual: the error control is per component, so the error of
  theta is <= K rtol T max|theta| (16 rad over the 120 s drive), of the velocities
  <= K rtol T 1.42 m/s; |d r/d theta| <= speed <= 1.42, |d r/d v| = 1, |d r/d omega| <= L/2:
  <= (1.42 x 16 + 1.42 + 0.5 x 0.43) K rtol T ~ 25 K rtol T.
A residual that the formulation solves for (an equation of the DAE, or the projection's
target) is held at the solver's tolerance, or at round-off.
"""

from __future__ import annotations

from dataclasses import dataclass

HORIZON = {"pendulum": 100.0, "vehicle": 120.0}  # s: about 50 pendulum periods; the source's drive
LADDER = (1e-4, 1e-6, 1e-8)
DAE_LADDER = (1e-4, 1e-7, 1e-10)
WIDE_LADDER = (1e-3, 1e-6, 1e-10)


@dataclass(frozen=True)
class Bound:
    model: str
    formulation: str
    residual: str
    rtols: tuple[float, ...]
    below: str  # max |r| < this expression of rtol and T
    growth: str  # "grows" (last quarter's max > 1.5 x the first's), "bounded" (no later quarter above it), or ""
    why: str

    def limit(self, rtol: float) -> float:
        return float(eval(self.below, {"__builtins__": {}}, {"rtol": rtol, "T": HORIZON[self.model]}))


_DRIFT = "not imposed: |grad r| {} times the global error K rtol T, K = {} /s"
_BAUMGARTE = "the feedback makes r obey a damped oscillator driven by the local errors (~rtol): bounded"
_PROJECTED = "projected onto it after every step (Newton to round-off)"
_SOLVED = "an equation of the DAE: IDA's Newton iteration holds it at the tolerance"

BOUNDS = [
    Bound("pendulum", "acceleration", "position_residual", LADDER, "100 * rtol * T", "grows",
          _DRIFT.format("= 2l = 2", 50)),
    Bound("pendulum", "acceleration", "velocity_residual", LADDER, "75 * rtol * T", "grows",
          _DRIFT.format("<= 1.5", 50)),
    Bound("pendulum", "acceleration", "energy_drift", LADDER, "500 * rtol * T", "grows",
          _DRIFT.format("<= m sqrt(v² + g²) < 10", 50)),
    Bound("pendulum", "baumgarte", "position_residual", LADDER, "10 * rtol", "bounded", _BAUMGARTE),
    Bound("pendulum", "baumgarte", "velocity_residual", LADDER, "10 * rtol", "bounded", _BAUMGARTE),
    Bound("pendulum", "projection", "position_residual", WIDE_LADDER, "1e-12", "", _PROJECTED),
    Bound("pendulum", "projection", "velocity_residual", WIDE_LADDER, "1e-12", "", _PROJECTED),
    Bound("pendulum", "velocity", "velocity_residual", DAE_LADDER, "5 * rtol", "", _SOLVED),
    Bound("pendulum", "velocity", "position_residual", DAE_LADDER, "1000 * rtol * T", "grows",
          _DRIFT.format("= 2l = 2", 500)),
    Bound("pendulum", "ggl", "position_residual", DAE_LADDER, "10 * rtol", "", _SOLVED),
    Bound("pendulum", "ggl", "velocity_residual", DAE_LADDER, "10 * rtol", "", _SOLVED),
    Bound("vehicle", "acceleration", "rear_axle_residual", LADDER, "1250 * rtol * T", "grows",
          _DRIFT.format("(per component) <= 25", 50)),
    Bound("vehicle", "acceleration", "front_axle_residual", LADDER, "1250 * rtol * T", "grows",
          _DRIFT.format("(per component) <= 25", 50)),
    Bound("vehicle", "baumgarte", "rear_axle_residual", LADDER, "10 * rtol", "bounded", _BAUMGARTE),
    Bound("vehicle", "baumgarte", "front_axle_residual", LADDER, "10 * rtol", "bounded", _BAUMGARTE),
    Bound("vehicle", "projection", "rear_axle_residual", WIDE_LADDER, "1e-12", "", _PROJECTED),
    Bound("vehicle", "projection", "front_axle_residual", WIDE_LADDER, "1e-12", "", _PROJECTED),
    Bound("vehicle", "velocity", "rear_axle_residual", DAE_LADDER, "10 * rtol", "", _SOLVED),
    Bound("vehicle", "velocity", "front_axle_residual", DAE_LADDER, "10 * rtol", "", _SOLVED),
]


def markdown_table() -> str:
    """The table as docs/formulations.md shows it."""
    lines = ["| model | formulation | residual | rtol (atol = rtol × 1e-3) | T [s] "
             "| max \\|r\\| below | growth | why |",
             "|---|---|---|---|---|---|---|---|"]
    for b in BOUNDS:
        rtols = ", ".join(f"{r:g}" for r in b.rtols)
        lines.append(f"| `{b.model}` | `{b.formulation}` | `{b.residual}` | {rtols} | {HORIZON[b.model]:g} | "
                     f"`{b.below}` | {b.growth or '–'} | {b.why.replace('|', chr(92) + '|')} |")
    return "\n".join(lines)
