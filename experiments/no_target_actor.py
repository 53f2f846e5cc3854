"""DDPGwB with and without the target actor on the three tasks.

  python experiments/no_target_actor.py [--tasks stacking] [--missing] [--max-runs N]

Results: results/<experiment>/<task>/<method>/seed<k>.json; figures and tables: experiments/plot.py.
"""

import sys

from common import main

if __name__ == "__main__":
    sys.exit(main("no_target_actor"))
