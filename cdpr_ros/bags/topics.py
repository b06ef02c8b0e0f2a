"""Topic names for recording and playback: absolute and hidden names, which topics a recorder
takes (names, a regex, or all), and a player's ``from:=to`` renames. Name validity itself is
rcl's; the callers that have rclpy pass it in."""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

from cdpr_ros.bags.errors import BagError

NameCheck = Callable[[str], str]  # '' if a (full) topic name is valid, else the reason


def is_hidden_topic(name: str) -> bool:
    """ROS hides names with a token starting with '_' (e.g. service event topics)."""
    return any(part.startswith("_") for part in name.split("/"))


def absolute_topic(name: str) -> str:
    return name if name.startswith("/") else "/" + name


SERVICE_EVENT_SUFFIX = "/_service_event"


def service_event_topic(service: str) -> str:
    """The topic a service's introspection events go to (rcl's ``<service>/_service_event``)."""
    return absolute_topic(service).rstrip("/") + SERVICE_EVENT_SUFFIX


def compile_regex(pattern: str) -> re.Pattern[str] | None:
    """The compiled ``pattern`` (None for ''); BagError naming it if it does not compile."""
    if not pattern:
        return None
    try:
        return re.compile(pattern)
    except re.error as exc:
        raise BagError(f"invalid regex {pattern!r}: {exc}") from None


def regex_error(values: dict, names: Sequence[str]) -> str | None:
    """The first of the ``names`` parameters in ``values`` that is not a valid regex, as
    ``name: reason``, or None."""
    for name in names:
        if name in values:
            try:
                compile_regex(values[name])
            except BagError as exc:
                return f"{name}: {exc}"
    return None


@dataclass(frozen=True)
class TopicSelection:
    """What a recorder takes: these names (hidden ones too), names matching ``regex``
    (re.fullmatch), or ``all`` topics; hidden names only when listed; the event topics of the
    ``services`` listed (``<service>/_service_event``), or of every service with
    ``all_services``; never a name matching ``exclude`` (re.fullmatch)."""

    topics: frozenset[str] = frozenset()
    regex: re.Pattern[str] | None = None
    all: bool = False
    exclude: re.Pattern[str] | None = None
    services: frozenset[str] = frozenset()
    all_services: bool = False

    @classmethod
    def of(cls, topics: Iterable[str], regex: str, all_topics: bool,
           exclude: str = "", services: Iterable[str] = (),
           all_services: bool = False) -> TopicSelection:
        """From the recorder's parameters (relative names taken from '/'); BagError for a bad
        regex."""
        return cls(frozenset(absolute_topic(t) for t in topics), compile_regex(regex),
                   all_topics, compile_regex(exclude),
                   frozenset(service_event_topic(s) for s in services), all_services)

    @property
    def empty(self) -> bool:
        return not (self.topics or self.regex or self.all or self.services or self.all_services)

    def wants(self, topic: str) -> bool:
        if self.exclude is not None and self.exclude.fullmatch(topic):
            return False
        if topic in self.topics or topic in self.services:
            return True
        if self.all_services and topic.endswith(SERVICE_EVENT_SUFFIX):
            return True
        if is_hidden_topic(topic):
            return False
        return self.all or bool(self.regex and self.regex.fullmatch(topic))

    def describe(self) -> str:
        """E.g. ``all topics, regex '/cdpr/.*', /a /b``."""
        return ", ".join(filter(None, [
            "all topics" if self.all else "",
            f"regex {self.regex.pattern!r}" if self.regex else "",
            " ".join(sorted(self.topics | self.services)),
            "every service's events" if self.all_services else "",
            f"excluding {self.exclude.pattern!r}" if self.exclude else ""]))


def parse_remap(rules: Sequence[str], name_error: NameCheck | None = None) -> dict[str, str]:
    """``['from:=to', ...]`` as {absolute from: absolute to}; ValueError naming the rule that
    is not ``from:=to`` or has a name ``name_error`` refuses."""
    remap: dict[str, str] = {}
    for rule in rules:
        src, sep, dst = rule.partition(":=")
        if not (sep and src.strip() and dst.strip()):
            raise ValueError(f"remap rule {rule!r} is not 'from:=to'")
        for name in (src, dst):
            reason = name_error(absolute_topic(name.strip())) if name_error else ""
            if reason:
                raise ValueError(f"remap rule {rule!r}: {reason}")
        remap[absolute_topic(src.strip())] = absolute_topic(dst.strip())
    return remap
