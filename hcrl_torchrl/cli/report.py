"""Aggregate training runs into the paper's tables (markdown + csv) and figures.

    python -m hcrl_torchrl.cli.report outputs/ multirun/ --out report/
"""

import argparse
from pathlib import Path

from hcrl_torchrl.training.report import write_report


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run, sweep or results directories (searched for eval.json and, "
                        "for unfinished runs, progress.json)")
    parser.add_argument("--out", default="report", help="output directory (default: report)")
    args = parser.parse_args()
    table = write_report(args.runs, args.out)
    print(open(f"{args.out}/report.md").read())
    print(f"{len(table['rows'])} cells -> {args.out}/report.md, report.csv, tar_cost.png, curves.png, "
          "curves_updates.png" + (", harmonic.png" if (Path(args.out) / "harmonic.png").exists() else ""))


if __name__ == "__main__":
    main()
