"""Image-based DDPGwB (two 128x128 views + proprioception) on the three tasks, 4e5 steps.

  python experiments/images.py [--tasks stacking] [--missing] [--max-runs N]

Results: results/<experiment>/<task>/<method>/seed<k>.json; figures and tables: experiments/plot.py.
"""

import sys

from common import main

if __name__ == "__main__":
    sys.exit(main("images"))
