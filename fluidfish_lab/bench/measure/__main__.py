"""`python -m fluidfish_lab.bench.measure [--quick | --substeps-table]`."""

import sys

from . import main, substeps_table

sys.exit(substeps_table() if "--substeps-table" in sys.argv else main("--quick" in sys.argv))
