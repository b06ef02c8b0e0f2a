"""Message definitions of installed types: interface files, full ros2msg texts, RIHS01 hashes,
and the generated Python classes (imported on demand; no rclpy needed)."""

from __future__ import annotations

import importlib
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, TypesysError, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype

from cdpr_ros.bags.errors import BagError


def interface_prefixes() -> list[Path]:
    """Install prefixes holding share/<pkg>/msg: AMENT_PREFIX_PATH, then this Python's prefix
    (the ros-jazzy-* wheels install into the venv without setting AMENT_PREFIX_PATH)."""
    env = os.environ.get("AMENT_PREFIX_PATH", "")
    prefixes = [Path(p) for p in env.split(os.pathsep) if p]
    return [*prefixes, Path(sys.prefix)]


def find_interface_file(msgtype: str, suffix: str = ".msg",
                        prefixes: Sequence[Path] | None = None) -> Path | None:
    """share/<pkg>/<msg|srv>/<Type><suffix> of an installed type ``pkg/msg/Type``."""
    pkg, kind, name = split_type(msgtype)
    for prefix in interface_prefixes() if prefixes is None else prefixes:
        path = prefix / "share" / pkg / kind / f"{name}{suffix}"
        if path.is_file():
            return path
    return None


def split_type(msgtype: str) -> tuple[str, str, str]:
    """``pkg/msg/Type`` as its three parts; BagError for anything else."""
    parts = msgtype.split("/")
    if len(parts) != 3 or not all(parts):
        raise BagError(f"not a ROS 2 type name (pkg/msg/Type): {msgtype!r}")
    return parts[0], parts[1], parts[2]


def import_message_class(msgtype: str) -> type | None:
    """The generated Python class of ``pkg/msg/Type`` (or ``pkg/srv/Type_Event``), or None."""
    try:
        pkg, kind, name = split_type(msgtype)
        cls = getattr(importlib.import_module(f"{pkg}.{kind}"), name)
    except (BagError, ImportError, AttributeError, ValueError):
        return None
    return cls if hasattr(cls, "get_fields_and_field_types") else None


class MessageDefinitions:
    """Full ros2msg definitions and RIHS01 hashes of installed types, from their .msg files.

    The .msg texts (and those of every nested type) are registered in an empty rosbags
    typestore; `generate_msgdef` then gives the concatenated definition rosbag2 stores. The hash
    is rosidl's (share/<pkg>/msg/<Type>.json) where installed, else rosbags' own.
    """

    def __init__(self, prefixes: Sequence[Path] | None = None) -> None:
        self.prefixes = list(interface_prefixes() if prefixes is None else prefixes)
        self.typestore = get_typestore(Stores.EMPTY)
        self._cache: dict[str, tuple[str, str]] = {}

    def get(self, msgtype: str) -> tuple[str, str]:
        """(definition text, RIHS01 hash) of ``msgtype``; BagError if a .msg file is missing.
        A service event type (``pkg/srv/Name_Event``) has its .srv text, as rosbag2 stores it."""
        if msgtype not in self._cache and _service_of(msgtype):
            self._cache[msgtype] = (self._event_definition(msgtype), self._rihs01(msgtype))
        if msgtype not in self._cache:
            pending: dict[str, Any] = {}
            self._collect(msgtype, pending)
            if pending:
                self.typestore.register(pending)
            text, _ = self.typestore.generate_msgdef(msgtype, ros_version=2)
            self._cache[msgtype] = (text, self._rihs01(msgtype))
        return self._cache[msgtype]

    def _collect(self, msgtype: str, pending: dict[str, Any]) -> None:
        if msgtype in self.typestore.fielddefs or msgtype in pending:
            return
        path = find_interface_file(msgtype, ".msg", self.prefixes)
        if path is None:
            raise BagError(f"no installed .msg definition for {msgtype}")
        try:
            types = get_types_from_msg(path.read_text(encoding="utf-8"), msgtype)
        except TypesysError as exc:  # what rosbags' parser raises on a bad definition
            raise BagError(f"cannot parse {path}: {exc}") from None
        pending.update(types)
        for _, desc in types[msgtype][1]:
            for nested in _nested_types(desc):
                self._collect(nested, pending)

    def installed(self, msgtype: str) -> tuple[type, str, str]:
        """(generated Python class, definition text, RIHS01 hash) of ``msgtype``, what a raw
        subscriber that records or forwards it needs; BagError saying which is missing."""
        cls = import_message_class(msgtype)
        if cls is None:
            raise BagError(f"type {msgtype} is not installed for this Python")
        text, rihs01 = self.get(msgtype)
        return cls, text, rihs01

    def _event_definition(self, msgtype: str) -> str:
        """The .srv text of a service event type, then (as in a message's definition) that of
        every message type its request and response use, each once."""
        service = _service_of(msgtype)
        path = find_interface_file(service, ".srv", self.prefixes)
        if path is None:
            raise BagError(f"no installed .srv definition for {service} (of {msgtype})")
        text = path.read_text(encoding="utf-8")
        nested: list[str] = []
        pkg, _, name = split_type(service)
        for half, part in zip(("Request", "Response"), _srv_halves(text), strict=True):
            parsed = f"{pkg}/msg/{name}_{half}"  # parsed as a message of its package
            try:
                types = get_types_from_msg(part, parsed)
            except TypesysError as exc:
                raise BagError(f"cannot parse {path}: {exc}") from None
            for _, desc in types[parsed][1]:
                for used in _nested_types(desc):
                    if used not in nested:
                        nested.append(used)
        parts = [text]
        for used in nested:
            full, _ = self.get(used)  # its own text first, then its nested ones
            parts.append(f"{'=' * 80}\nMSG: {used.replace('/msg/', '/')}\n{full}")
        return "\n".join(parts)

    def _rihs01(self, msgtype: str) -> str:
        # rosidl writes a service's hashes (its _Event, _Request, _Response too) in <Srv>.json
        path = find_interface_file(_service_of(msgtype) or msgtype, ".json", self.prefixes)
        if path is not None:
            try:
                hashes = json.loads(path.read_text(encoding="utf-8"))["type_hashes"]
                for entry in hashes:
                    if entry["type_name"] == msgtype:
                        return str(entry["hash_string"])
            except (OSError, ValueError, KeyError, TypeError):
                pass
        return self.typestore.hash_rihs01(msgtype)


def _service_of(msgtype: str) -> str:
    """``pkg/srv/Name`` of a service event type ``pkg/srv/Name_Event``, else ''."""
    parts = msgtype.split("/")
    if len(parts) == 3 and parts[1] == "srv" and parts[2].endswith("_Event"):
        return msgtype[: -len("_Event")]
    return ""


def _srv_halves(text: str) -> tuple[str, str]:
    """A .srv file's request and response parts (split at the '---' line)."""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.strip() == "---":
            return "\n".join(lines[:i]) + "\n", "\n".join(lines[i + 1:]) + "\n"
    raise BagError("a .srv file without its '---' line")


def definition_hash(msgtype: str, text: str) -> str:
    """RIHS01 hash of a stored ros2msg definition text ('' if it cannot be parsed)."""
    try:
        store = get_typestore(Stores.EMPTY)
        store.register(get_types_from_msg(text, msgtype))
        return store.hash_rihs01(msgtype)
    except (TypesysError, KeyError):  # unparsable, or a nested type not in the text: no hash
        return ""  # rather than no bag


def _nested_types(desc: Any) -> list[str]:
    kind, arg = desc
    if kind == Nodetype.NAME:
        return [arg]
    if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        return _nested_types(arg[0])
    return []
