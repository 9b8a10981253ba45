"""Mesh-convergence study of the cap from finished run directories (``pyotm.cases.cap.convergence``).

    python examples/cap_convergence.py runs/tiny runs/default runs/fine [--png docs/images/cap_convergence.png]

Prints the markdown table of docs/cap_case.md (coarse to fine, with the observed order of the
witness velocity over the three finest runs) and writes the convergence plot.
"""

import argparse
import sys

from pyotm.cases.cap.convergence import markdown_table, plot, run_metrics
from pyotm.errors import UserError


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dirs", nargs="+", help="finished cap run directories")
    parser.add_argument("--png", default="docs/images/cap_convergence.png", help="plot to write")
    args = parser.parse_args(argv)
    rows = [run_metrics(d) for d in args.run_dirs]
    print(markdown_table(rows))
    print(f"\nplot: {plot(rows, args.png)}")


if __name__ == "__main__":
    try:
        main()
    except UserError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
