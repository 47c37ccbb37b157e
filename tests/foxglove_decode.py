"""Decode Foxglove's protobuf messages in tests, from the schema a channel carries (a serialized
FileDescriptorSet, as in MCAP files and Foxglove's WebSocket advertisements), with ``protobuf``."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np


@lru_cache(maxsize=None)
def message_class(name: str, data: bytes) -> Any:
    """The generated message class of schema ``name`` (e.g. foxglove.FrameTransforms)."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    fds = descriptor_pb2.FileDescriptorSet.FromString(data)
    pool = descriptor_pool.DescriptorPool()
    pending = list(fds.file)
    while pending:  # dependencies first
        done = []
        for fd in pending:
            try:
                pool.Add(fd)
                done.append(fd)
            except TypeError:
                continue
        if not done:
            raise ValueError(f"cannot load the descriptors of {name}")
        pending = [fd for fd in pending if fd not in done]
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


def decode(name: str, schema: bytes, payload: bytes) -> Any:
    return message_class(name, bytes(schema)).FromString(payload)


def quat_mat(q: Any) -> np.ndarray:
    """Rotation matrix of a foxglove.Quaternion (x, y, z, w)."""
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def frame_pose(transforms: Any, frame: str, root: str = "world") -> tuple[np.ndarray, np.ndarray]:
    """(position, rotation) of ``frame`` in ``root`` composed along a FrameTransforms' tree."""
    by_child = {tr.child_frame_id: tr for tr in transforms.transforms}
    chain = []
    f = frame
    while f != root:
        tr = by_child[f]  # KeyError: the tree does not reach root
        chain.append(tr)
        f = tr.parent_frame_id
    p, R = np.zeros(3), np.eye(3)
    for tr in reversed(chain):
        t = tr.translation
        p = p + R @ np.array([t.x, t.y, t.z])
        R = R @ quat_mat(tr.rotation)
    return p, R
