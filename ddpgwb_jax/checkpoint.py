"""Checkpoints of whole training states: one msgpack file, written atomically.

The state is flattened to its leaves (PRNG keys as their raw key data) and serialised with
flax's msgpack serialiser; restoring unflattens into the structure of a template state of the
same config (e.g. `jax.eval_shape` of `init`), checking every shape and dtype, so a checkpoint
from another config is refused instead of being misread. The file ends with a 20-byte trailer
(magic, payload length, CRC-32 of the payload), so that `verify` names a truncated or damaged
file as such before any work; files written before the trailer existed are read as before.
"""

import os
import struct
import zlib
from pathlib import Path

import jax
import msgpack
import numpy as np
from flax import serialization

_MAGIC = b"DDPGWBCK"
_TRAILER = struct.Struct("<8sQI")  # magic, payload bytes, CRC-32


def _crc(data) -> int:
    crc, view = 0, memoryview(data)
    for i in range(0, len(view), 1 << 26):
        crc = zlib.crc32(view[i:i + (1 << 26)], crc)
    return crc


def _payload(path: Path) -> tuple[bytes, bool]:
    """(the file's msgpack payload, whether a trailer checked it).

    A file without the trailer (written before it existed, or cut short) is returned whole and
    unchecked; msgpack then refuses it if it is incomplete.
    """
    data = memoryview(path.read_bytes())
    magic, size, crc = _TRAILER.unpack(data[-_TRAILER.size:]) if len(data) >= _TRAILER.size \
        else (b"", 0, 0)
    if magic != _MAGIC:
        return bytes(data), False
    body = data[:-_TRAILER.size]
    if size != len(body) or crc != _crc(body):
        raise ValueError(f"checkpoint {path} is damaged: its length or checksum does not match")
    return bytes(body), True


def verify(path: str | Path) -> dict:
    """Checks a whole checkpoint file (length and checksum, or that it parses); returns its meta.

    Raises:
      FileNotFoundError: when there is no checkpoint.
      ValueError: `checkpoint <path> is damaged: ...` when it is truncated or corrupt.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    payload, checked = _payload(path)
    try:
        if not checked:
            serialization.msgpack_restore(payload)
        return read_meta(path)
    except Exception as err:  # noqa: BLE001 - msgpack raises several kinds
        raise ValueError(f"checkpoint {path} is damaged: {err}") from None


def _is_key(x) -> bool:
    return jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def save(path: str | Path, tree, meta: dict) -> None:
    """Writes `tree` (any pytree of arrays) and JSON-able `meta` to `path`, atomically.

    Under jax.distributed every process must call it (shards are gathered); process 0 writes.
    """
    from ddpgwb_jax import distributed

    leaves = distributed.to_host([jax.random.key_data(x) if _is_key(x) else x
                                  for x in jax.tree.leaves(tree)])
    if not distributed.is_main():
        return
    payload = {"meta": meta, "leaves": {str(i): np.asarray(x) for i, x in enumerate(leaves)}}
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    body = serialization.msgpack_serialize(payload)
    with open(tmp, "wb") as f:
        f.write(body)
        f.write(_TRAILER.pack(_MAGIC, len(body), _crc(body)))
    os.replace(tmp, path)  # a crash mid-write leaves the previous checkpoint intact


def read_meta(path: str | Path) -> dict:
    """The `meta` a checkpoint was saved with, read without its arrays (only the file's head).

    Raises:
      FileNotFoundError: when there is no checkpoint.
      ValueError: when the file holds no meta.
    """
    with open(path, "rb") as f:
        unpacker = msgpack.Unpacker(f, raw=False)
        for _ in range(unpacker.read_map_header()):
            if unpacker.unpack() == "meta":
                return unpacker.unpack()
            unpacker.skip()
    raise ValueError(f"checkpoint {path} holds no meta")


def restore(path: str | Path, template) -> tuple[object, dict]:
    """Reads a checkpoint into the structure of `template`.

    Args:
      path: the checkpoint file.
      template: a pytree (arrays or ShapeDtypeStructs) with the saved structure.

    Returns:
      (tree, meta).

    Raises:
      FileNotFoundError: when there is no checkpoint.
      ValueError: when the checkpoint does not match the template.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    payload = serialization.msgpack_restore(_payload(path)[0])
    template_leaves, treedef = jax.tree.flatten(template)
    saved = payload["leaves"]
    if len(saved) != len(template_leaves):
        raise ValueError(f"checkpoint {path} holds {len(saved)} arrays, this config needs "
                         f"{len(template_leaves)}")
    leaves = []
    for i, t in enumerate(template_leaves):
        x = np.asarray(saved[str(i)])
        if _is_key(t):
            impl = jax.random.key_impl(t) if isinstance(t, jax.Array) else None
            if x.shape[: len(t.shape)] != tuple(t.shape):
                raise ValueError(f"checkpoint {path} does not match this config (key {i})")
            leaves.append(jax.random.wrap_key_data(x, impl=impl))
            continue
        if x.shape != tuple(t.shape) or x.dtype != t.dtype:
            raise ValueError(f"checkpoint {path} does not match this config: array {i} is "
                             f"{x.dtype}{list(x.shape)}, expected {t.dtype}{list(t.shape)}")
        leaves.append(x)
    return jax.tree.unflatten(treedef, leaves), payload["meta"]
