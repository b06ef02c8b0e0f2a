"""A Foxglove WebSocket client for tests, on ``websockets`` (not the SDK that serves): the
protocol as the Foxglove app speaks it (subprotocol ``foxglove.sdk.v1``; JSON control messages,
binary message data and service calls, https://github.com/foxglove/ws-protocol). A reader thread
files what arrives by kind; the test waits on it."""

from __future__ import annotations

import json
import struct
import threading
import time
from collections.abc import Callable
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # server -> client: u8 op, u32 subscription id, u64 log time, payload
SERVICE_CALL_RESPONSE = 0x03  # u8 op, u32 service id, u32 call id, u32 len, encoding, payload
SERVICE_CALL_REQUEST = 0x02  # client -> server, same layout


class FoxgloveClient:
    """One connection: ``channels`` by topic, ``services`` by name, ``messages`` by topic
    ((log time ns, payload) each), ``statuses``, parameter replies by request id."""

    def __init__(self, url: str, timeout: float = 10.0) -> None:
        self.ws = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=timeout)  # type: ignore[list-item]
        self.lock = threading.Lock()
        self.server_info: dict[str, Any] = {}
        self.channels: dict[str, dict[str, Any]] = {}
        self.services: dict[str, dict[str, Any]] = {}
        self.messages: dict[str, list[tuple[int, bytes]]] = {}
        self.statuses: list[dict[str, Any]] = []
        self.replies: dict[str, list[dict[str, Any]]] = {}
        self.calls: dict[int, tuple[str, Any]] = {}  # call id -> ("ok", payload) / ("error", text)
        self._subscriptions: dict[int, str] = {}
        self._next = 0
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        try:
            while True:
                frame = self.ws.recv()
                if isinstance(frame, str):
                    self._on_text(json.loads(frame))
                else:
                    self._on_binary(frame)
        except ConnectionClosed:
            pass

    def _on_text(self, msg: dict[str, Any]) -> None:
        with self.lock:
            op = msg["op"]
            if op == "serverInfo":
                self.server_info = msg
            elif op == "advertise":
                for channel in msg["channels"]:
                    self.channels[channel["topic"]] = channel
            elif op == "advertiseServices":
                for service in msg["services"]:
                    self.services[service["name"]] = service
            elif op == "status":
                self.statuses.append(msg)
            elif op == "parameterValues":
                self.replies.setdefault(msg.get("id", ""), []).append(msg)
            elif op == "serviceCallFailure":
                self.calls[msg["callId"]] = ("error", msg["message"])

    def _on_binary(self, frame: bytes) -> None:
        op = frame[0]
        with self.lock:
            if op == MESSAGE_DATA:
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                topic = self._subscriptions.get(sub)
                if topic is not None:
                    self.messages.setdefault(topic, []).append((log_time, bytes(frame[13:])))
            elif op == SERVICE_CALL_RESPONSE:
                _, call, length = struct.unpack_from("<III", frame, 1)
                self.calls[call] = ("ok", bytes(frame[13 + length:]))

    def _id(self) -> int:
        self._next += 1
        return self._next

    def wait(self, predicate: Callable[[], Any], timeout: float, what: str) -> Any:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                value = predicate()
            if value:
                return value
            time.sleep(0.02)
        raise TimeoutError(f"timed out after {timeout} s waiting for {what}")

    def subscribe(self, topic: str, timeout: float = 20.0) -> None:
        channel = self.wait(lambda: self.channels.get(topic), timeout,
                            f"the bridge to advertise {topic} (has {sorted(self.channels)})")
        sub = self._id()
        with self.lock:
            self._subscriptions[sub] = topic
        self.ws.send(json.dumps({"op": "subscribe",
                                 "subscriptions": [{"id": sub, "channelId": channel["id"]}]}))

    def get_parameters(self, names: list[str], timeout: float = 20.0) -> dict[str, Any]:
        return self._parameters({"op": "getParameters", "parameterNames": names}, timeout)

    def set_parameters(self, values: dict[str, Any], timeout: float = 20.0) -> dict[str, Any]:
        return self._parameters({"op": "setParameters", "parameters": [
            {"name": k, "value": v} for k, v in values.items()]}, timeout)

    def _parameters(self, request: dict[str, Any], timeout: float) -> dict[str, Any]:
        ident = f"r{self._id()}"
        self.ws.send(json.dumps({**request, "id": ident}))
        reply = self.wait(lambda: self.replies.get(ident), timeout, f"{request['op']} reply")
        return {p["name"]: p.get("value") for p in reply[0]["parameters"]}

    def call_service(self, name: str, payload: bytes = b"\x00\x01\x00\x00",
                     encoding: str = "cdr", timeout: float = 20.0) -> tuple[str, Any]:
        """("ok", response payload) or ("error", the server's message). The default payload is
        an empty CDR message (the encapsulation header alone)."""
        service = self.wait(lambda: self.services.get(name), timeout, f"service {name}")
        call = self._id()
        enc = encoding.encode()
        self.ws.send(struct.pack("<BIII", SERVICE_CALL_REQUEST, service["id"], call, len(enc))
                     + enc + payload)
        return self.wait(lambda: self.calls.get(call), timeout, f"the answer of {name}")

    def close(self) -> None:
        self.ws.close()
        self.thread.join(timeout=5)
