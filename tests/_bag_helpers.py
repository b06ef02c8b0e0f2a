"""Helpers shared by the bag tests."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore


def embedded_typestore(reader: Reader):
    """A typestore built only from the definitions stored in the bag."""
    store = get_typestore(Stores.EMPTY)
    for conn in reader.connections:
        if conn.msgtype not in store.fielddefs:
            store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
    return store


@contextmanager
def spun_node(name: str) -> Iterator:
    """A node of this process in a context of its own, spun in a background thread."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node(name, context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        yield node
    finally:
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        thread.join(timeout=2.0)
