"""Learning curves (eval and training success vs env steps) of table1's runs.

  python experiments/learning_curves.py [--tasks stacking] [--missing] [--max-runs N]

Results: results/<experiment>/<task>/<method>/seed<k>.json; figures and tables: experiments/plot.py.
"""

import sys

from common import main

if __name__ == "__main__":
    sys.exit(main("learning_curves"))
