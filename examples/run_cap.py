"""The Campbell et al. (2007) spherical cap of Li, Pandolfi & Ortiz (2014), end to end.

    python examples/run_cap.py                      # default resolution, outputs in runs/cap
    python examples/run_cap.py --resolution paper   # ~932k material points
    python examples/run_cap.py --help

The same as ``pyotm run cap``.
"""

import sys

from pyotm.cli import main

if __name__ == "__main__":
    sys.exit(main(["run", "cap", *sys.argv[1:]]))
