"""Run every benchmark: ``python -m benchmarks [--quick] [NAME ...]``.

Machines here are shared and noisy, so each benchmark times driftlab and its baseline
side by side in the same run and reports the ratio; absolute numbers are context only.
Each module in ``MODULES`` has ``run(quick: bool) -> list[dict]`` returning rows with the
keys ``benchmark``, ``driftlab``, ``baseline`` (numbers, in ``unit``), ``unit``,
``ratio`` (> 1: driftlab is better) and ``against`` (what the baseline is).
Results are printed; a full run (every benchmark, not ``--quick``) writes them to
``benchmarks/results.json`` and to the results table of docs/benchmarks.md, any other run to
``benchmarks/results-partial.json`` (not tracked).
"""

import argparse
import importlib
import json
import os
import platform
import re
from pathlib import Path

MODULES = ["rhs", "backends", "fixed_step", "sweep", "recording", "memory", "replay", "study", "compiled", "mujoco"]  # modules of this package, in the order they run
RESULTS = Path(__file__).with_name("results.json")
PARTIAL = Path(__file__).with_name("results-partial.json")
PAGE = Path(__file__).parent.parent / "docs" / "benchmarks.md"  # holds the results table
TABLE = re.compile(r"(<!-- benchmark results: .*? -->\n).*?(<!-- end of benchmark results -->)", re.S)


def table(results: dict) -> str:
    """The Markdown results table of a results.json, as docs/benchmarks.md shows it."""
    lines = [f"Measured on {results['machine']}, Python {results['python']}, {results['cpus']} CPUs.", "",
             "| benchmark | driftlab | baseline | ratio | against |", "|---|---:|---:|---:|---|"]
    for row in results["results"]:
        lines.append(f"| {row['benchmark']} | {row['driftlab']:.4g} {row['unit']} "
                     f"| {row['baseline']:.4g} {row['unit']} | {row['ratio']:.2f}x | {row['against'].replace('|', '/')} |")
    return "\n".join(lines) + "\n"


def write_results_table(results: dict) -> None:
    text = PAGE.read_text()
    if not TABLE.search(text):
        raise SystemExit(f"{PAGE}: no '<!-- benchmark results: ... -->' marker to write the table under")
    PAGE.write_text(TABLE.sub(lambda m: m.group(1) + table(results) + m.group(2), text, count=1))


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
    results = {"machine": platform.machine(), "python": platform.python_version(), "cpus": os.cpu_count(),
               "quick": args.quick, "results": rows}
    full = not args.quick and not args.names
    (RESULTS if full else PARTIAL).write_text(json.dumps(results, indent=2) + "\n")
    if full:
        write_results_table(results)


if __name__ == "__main__":
    main()
