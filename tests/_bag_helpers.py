"""Helpers shared by the bag tests."""

from __future__ import annotations

from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore


def embedded_typestore(reader: Reader):
    """A typestore built only from the definitions stored in the bag."""
    store = get_typestore(Stores.EMPTY)
    for conn in reader.connections:
        if conn.msgtype not in store.fielddefs:
            store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
    return store
