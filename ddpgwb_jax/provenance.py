"""Where a result came from: card, date, command and git revision, stamped into results files.

Every script that writes a file under `results/` (and the run summaries) starts its document
with `stamp(command)`, so each number can be traced to the card, day, command line and commit
that produced it.
"""

import datetime
import os
import shlex
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def git_revision() -> str:
    """The tree's git revision (with "-dirty" for uncommitted edits), `$DDPGWB_GIT_REVISION` first.

    A copy of the tree shipped to another machine may carry no git metadata, or another commit's.
    """
    if os.environ.get("DDPGWB_GIT_REVISION"):
        return os.environ["DDPGWB_GIT_REVISION"]
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=ROOT, capture_output=True, text=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return rev + ("-dirty" if dirty else "")


def script_command(argv: list[str] | None = None) -> str:
    """The command line of the running script, as `python <script> <args>`."""
    argv = sys.argv if argv is None else argv
    script = Path(argv[0])
    try:
        script = script.resolve().relative_to(ROOT)
    except ValueError:
        pass
    return shlex.join(["python", str(script), *argv[1:]])


def stamp(command: str | None = None) -> dict:
    """{card, date, command, git_revision}: the head of every results document.

    Args:
      command: the command line; default: the running script's (`script_command`).
    """
    from ddpgwb_jax.distributed import card

    return {"card": card(), "date": datetime.date.today().isoformat(),
            "command": script_command() if command is None else command,
            "git_revision": git_revision()}
