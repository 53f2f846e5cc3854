"""Table 1: HER, DDPG w/BC+Demo, Residual RL, the base controller and DDPGwB on the three tasks.

  python experiments/table1.py [--tasks stacking] [--missing] [--max-runs N]

Results: results/<experiment>/<task>/<method>/seed<k>.json; figures and tables: experiments/plot.py.
"""

import sys

from common import main

if __name__ == "__main__":
    sys.exit(main("table1"))
