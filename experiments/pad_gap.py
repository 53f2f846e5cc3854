"""Table 1 and the no-target-actor ablation with the closed finger pads 2 cm apart (`pad_gap=0.02`).

  python experiments/pad_gap.py [--tasks stacking] [--methods ddpgwb,base] [--missing]
                                [--set preset=wide]

Beside table1's cells (pads touching, the scenes' default): whether the finger geometry, which
changes how the exploration noise spoils the release (docs/experiments.md), changes DDPGwB's
margin over its controller, and every method's cell with the gap, so that the gap can become the
scenes' default with its Table 1 whole. Results: results/pad_gap/<task>/<method>/; the tables:
experiments/plot.py.
"""

import sys

from common import main

if __name__ == "__main__":
    sys.exit(main("pad_gap"))
