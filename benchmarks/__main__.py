"""Run every benchmark: ``python -m benchmarks [--quick]``.

Machines here are shared and noisy, so each benchmark times driftlab and its baseline
side by side in the same run and reports the ratio; absolute times are for context only.
Results are printed and written to ``benchmarks/results.json``.
"""

import argparse
import json
import platform
from pathlib import Path

from benchmarks import rhs

RESULTS = Path(__file__).with_name("results.json")


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (a smoke run)")
    args = parser.parse_args()
    scale = 10 if args.quick else 1
    results = rhs.run(number=20_000 // scale, repeat=7 if not args.quick else 3)
    print(f"{'benchmark':<22}{'driftlab':>12}{'baseline':>12}{'ratio':>9}  baseline")
    for r in results:
        print(f"{r['benchmark']:<22}{r['driftlab_us']:>10.2f}us{r['baseline_us']:>10.2f}us"
              f"{r['speedup']:>8.2f}x  {r['baseline']}")
    RESULTS.write_text(json.dumps({"machine": platform.machine(), "python": platform.python_version(),
                                   "quick": args.quick, "results": results}, indent=2) + "\n")


if __name__ == "__main__":
    main()
