"""Run every benchmark: ``python -m benchmarks [--quick] [NAME ...]``.

Machines here are shared and noisy, so each benchmark times driftlab and its baseline
side by side in the same run and reports the ratio; absolute numbers are context only.
Each module in ``MODULES`` has ``run(quick: bool) -> list[dict]`` returning rows with the
keys ``benchmark``, ``driftlab``, ``baseline`` (numbers, in ``unit``), ``unit``,
``ratio`` (> 1: driftlab is better) and ``against`` (what the baseline is).
Results are printed and written to ``benchmarks/results.json``.
"""

import argparse
import importlib
import json
import platform
from pathlib import Path

MODULES = ["rhs", "backends", "sweep", "recording", "memory", "replay", "study"]  # modules of this package, in the order they run
RESULTS = Path(__file__).with_name("results.json")


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    parser.add_argument("names", nargs="*", metavar="NAME", help=f"only these benchmarks (of: {', '.join(MODULES)})")
    args = parser.parse_args()
    unknown = set(args.names) - set(MODULES)
    if unknown:
        parser.error(f"unknown benchmark {sorted(unknown)[0]!r} (known: {', '.join(MODULES)})")
    rows = []
    print(f"{'benchmark':<34}{'driftlab':>14}{'baseline':>14}  {'ratio':>7}  against")
    for name in args.names or MODULES:
        for row in importlib.import_module(f"benchmarks.{name}").run(quick=args.quick):
            rows.append(row)
            print(f"{row['benchmark']:<34}{row['driftlab']:>11.4g} {row['unit']:<2}{row['baseline']:>11.4g} "
                  f"{row['unit']:<2} {row['ratio']:>6.2f}x  {row['against']}", flush=True)
    RESULTS.write_text(json.dumps({"machine": platform.machine(), "python": platform.python_version(),
                                   "quick": args.quick, "results": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
