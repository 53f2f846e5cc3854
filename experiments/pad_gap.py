"""DDPGwB and its base controller with the closed finger pads 2 cm apart (`pad_gap=0.02`).

  python experiments/pad_gap.py [--tasks stacking] [--missing] [--set preset=wide]

Beside table1's DDPGwB and base cells (pads touching, the scenes' default): whether the finger
geometry, which changes how the exploration noise spoils the release (docs/experiments.md),
changes DDPGwB's margin over its controller. Results: results/pad_gap/<task>/<method>/; the
table: experiments/plot.py.
"""

import sys

from common import main

if __name__ == "__main__":
    sys.exit(main("pad_gap"))
