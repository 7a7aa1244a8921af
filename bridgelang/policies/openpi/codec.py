"""openpi's msgpack-numpy frames, decoded without trusting the sender's dtype.

openpi-client's ``msgpack_numpy.unpackb`` builds each array with ``np.ndarray(buffer=...,
dtype=...)`` from whatever dtype the frame names. For an object dtype that is an array of
pointers read from the frame's bytes, and the first touch of it crashes the process: one
crafted frame would kill a server, or a client. Here a dtype that holds pointers or opaque
records (kinds ``O`` and ``V``, openpi's own packer refuses to send them) is refused with a
``ValueError``; everything else decodes as openpi's does.
"""

from __future__ import annotations

import msgpack
import numpy as np


def plain_dtype(descr) -> np.dtype:
    dtype = np.dtype(descr)
    if dtype.hasobject or dtype.kind == "V":
        raise ValueError(f"refused array dtype {descr!r}: object and record arrays cannot be sent (numbers, "
                         "booleans and strings can)")
    return dtype


def unpack_array(obj: dict):
    if b"__ndarray__" in obj:
        return np.ndarray(buffer=obj[b"data"], dtype=plain_dtype(obj[b"dtype"]), shape=obj[b"shape"])
    if b"__npgeneric__" in obj:
        return plain_dtype(obj[b"dtype"]).type(obj[b"data"])
    return obj


def unpackb(data: bytes):
    return msgpack.unpackb(data, object_hook=unpack_array)
