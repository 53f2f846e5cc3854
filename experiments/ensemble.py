"""Table 2: Base 0, Base 1, DDPGwB with each and with both; cup-cup, 1e6 steps, 140-step episodes.

  python experiments/ensemble.py [--tasks stacking] [--missing] [--max-runs N]

Results: results/<experiment>/<task>/<method>/seed<k>.json; figures and tables: experiments/plot.py.
"""

import sys

from common import main

if __name__ == "__main__":
    sys.exit(main("ensemble"))
