"""MuJoCo MJX, imported with its notice about the optional Warp backend left out.

`mujoco.mjx` prints "Failed to import warp ..." to stdout on every import where the optional
`warp` package is absent. We use MJX's JAX backend only (`EnvConfig.impl` can pick Warp where
it is installed), so the notice is dropped; anything else MJX prints is passed on.
"""

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()) as _out:
    from mujoco import mjx  # noqa: F401

_rest = [ln for ln in _out.getvalue().splitlines()
         if ln and not ln.startswith(("Failed to import warp", "Failed to import mujoco_warp"))]
if _rest:
    print("\n".join(_rest))

__all__ = ["mjx"]
