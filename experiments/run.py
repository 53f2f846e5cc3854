"""Run (or list) the missing cells of any experiments: `python experiments/run.py all --missing`."""

import sys

from common import main

if __name__ == "__main__":
    sys.exit(main("all"))
