"""Live view (ROS-free): a Foxglove WebSocket server on loopback that streams raw ROS 2 messages.

It serves what the recorder already has — topic, ``pkg/msg/Type``, ``ros2msg`` definition and CDR
bytes — like the MCAP channels, so Foxglove decodes every type. Latched topics (e.g. the plan) are
sent again to a viewer that subscribes later. The server binds to loopback only unless
``allow_remote=True`` (it has no authentication). How to use it: docs/recording.md.
"""
from __future__ import annotations

import threading
from typing import Any

from bezier_leap.bag import message_definition, normalize_type

__all__ = ["LiveView", "LiveViewError", "LOOPBACK_HOSTS"]

LOOPBACK_HOSTS = ("127.0.0.1", "::1", "localhost")
DEFAULT_PORT = 8765


class LiveViewError(RuntimeError):
    """The live view cannot start (port in use, non-loopback host, foxglove-sdk missing)."""


class LiveView:
    """Stream raw CDR messages to Foxglove clients. Thread-safe for :meth:`log`."""

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1", name: str = "bezier_leap",
                 allow_remote: bool = False) -> None:
        if host not in LOOPBACK_HOSTS and not allow_remote:
            raise LiveViewError(f"live view host {host!r} is not a loopback address; the server has no "
                                f"authentication (pass allow_remote=True to expose it anyway)")
        try:  # foxglove-sdk is optional: imported only when a live view is asked for
            import foxglove
            from foxglove.websocket import ServerListener  # noqa: F401 - only checks the API is there
        except ImportError as exc:
            raise LiveViewError(f"the live view needs foxglove-sdk (pip install foxglove-sdk): {exc}") from None
        self._fg = foxglove
        self._ctx = foxglove.Context()
        self._lock = threading.Lock()
        self._channels: dict[str, Any] = {}
        self._latched: dict[str, tuple[bytes, int] | None] = {}
        view = self

        class _Listener:
            def on_subscribe(self, client: Any, channel: Any) -> None:
                topic = getattr(channel, "topic", None)
                if topic in view._latched:
                    # re-send outside the server's callback thread
                    threading.Thread(target=view._resend, args=(topic,), daemon=True).start()

        try:
            self._server = foxglove.start_server(name=name, host=host, port=int(port), context=self._ctx,
                                                 server_listener=_Listener())
        except Exception as exc:  # noqa: BLE001 - the SDK raises its own error types
            raise LiveViewError(f"cannot start the live view on {host}:{port}: {exc}") from None
        self.host = host

    @property
    def port(self) -> int:
        """The TCP port the server listens on (the actual one if 0 was asked for)."""
        return int(self._server.port)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def add_topic(self, topic: str, msgtype: str, definition: str | None = None, latched: bool = False) -> None:
        """Advertise a topic (``pkg/msg/Type``); the definition defaults to the installed .msg files."""
        full = normalize_type(msgtype)
        text = definition if definition is not None else message_definition(full)
        with self._lock:
            if topic in self._channels:
                return
            schema = self._fg.Schema(name=full, encoding="ros2msg", data=text.encode())
            self._channels[topic] = self._fg.Channel(topic, schema=schema, message_encoding="cdr",
                                                     context=self._ctx)
            if latched:
                self._latched[topic] = None

    def log(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Send one CDR message to the clients subscribed to ``topic`` (ignored if not advertised)."""
        ch = self._channels.get(topic)
        if ch is None:
            return
        if topic in self._latched:
            self._latched[topic] = (bytes(data), int(log_time_ns))
        ch.log(bytes(data), log_time=int(log_time_ns))

    def _resend(self, topic: str) -> None:
        last = self._latched.get(topic)
        ch = self._channels.get(topic)
        if last is not None and ch is not None:
            ch.log(last[0], log_time=last[1])

    def close(self) -> None:
        """Stop the server (idempotent)."""
        server, self._server = getattr(self, "_server", None), None
        if server is not None:
            server.stop()

    def __enter__(self) -> "LiveView":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
