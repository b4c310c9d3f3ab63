"""``ServerLink``: the bridge's WebSocket link to the server (telemetry out, commands in), on its own thread.

Protocol (``cowalk.wire``): ``hello`` {protocol_version, serial, columns, rate_hz} → ``welcome`` {device_id,
keepalive_s, lost_timeout_s}; then binary telemetry batches every ``batch_ms``, a ``status`` about once a
second, an ``alarm`` {state: raised|cleared, code, node, bus, text, severity} whenever the active set
changes, a ``pong`` for every ``ping``, and an ``ack`` {id, ok, applied|error, expired} for every
``command`` {id, kind, payload, age_s}. The device token goes in the ``X-Device-Token`` header.

Reaction to losing the server (nothing received for the ``lost_timeout_s`` of the welcome, or the socket
closes):

- the device keeps its current settings and keeps walking or standing as it was: the link is supervisory,
  not in the control loop (a therapist can always press the orthosis's own STOP);
- a command is applied only if it is fresh (``link_commands``): one older than ``COMMAND_MAX_AGE_S``
  when it arrives (it waited in the outbox while the link was down) is acknowledged as expired and not
  applied — except STOP, which is always applied, since standing still is the safe state and the session
  is already STOPPED on the server;
- samples produced while disconnected are drained and dropped (counted in ``LinkStats.samples_dropped``);
  the raw CAN recording, if any, keeps everything;
- alarms raised or cleared meanwhile are reported after the reconnect (each once);
- it reconnects with exponential backoff (``RECONNECT_MIN_S`` doubling to ``RECONNECT_MAX_S``).
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

from websockets.exceptions import ConnectionClosed, InvalidHandshake, InvalidURI
from websockets.sync.client import ClientConnection, connect

from cowalk.wire import MAX_BATCH_ROWS, PROTOCOL_VERSION, MessageType, TelemetryBatch, encode_batch
from device_bridge.alarms import Alarm, AlarmSource
from device_bridge.bridge import Bridge
from device_bridge.decoder import SAMPLE_COLUMNS
from device_bridge.errors import BridgeError
from device_bridge.link_commands import COMMAND_MAX_AGE_S, CommandRunner, Outcome

logger = logging.getLogger(__name__)

DEVICE_TOKEN_HEADER = "X-Device-Token"
SAMPLE_RATE_HZ = 1000.0
STATUS_PERIOD_S = 1.0
"""A ``status`` goes out this often, in s."""
ALARM_SCAN_S = 0.1
"""The active alarms are compared with the reported ones this often, in s."""
WELCOME_TIMEOUT_S = 5.0
DEFAULT_LOST_TIMEOUT_S = 3.0
"""Server silence that ends a connection, in s, until the welcome gives the server's own value."""
RECONNECT_MIN_S = 0.2
RECONNECT_MAX_S = 5.0
READBACK_POLL_S = 0.1
"""A setting the controller has not taken yet (the gait period waits for a heel strike) is re-read this
often, in s, and acknowledged again once it reads back as requested."""


class ServerLinkError(BridgeError):
    """The server broke the link protocol (or refused the bridge)."""


@dataclass
class LinkStats:
    """What the link did since it started.

    Attributes:
        connected: a link is open now.
        connects: links opened (welcome received).
        batches_sent, samples_sent: telemetry sent.
        samples_dropped: samples drained while no link was open (the bus recording keeps them).
        commands_applied, commands_expired, commands_failed: commands by outcome.
        server_errors: ``error`` messages received from the server.
        device_id: the server's id of this device (from the welcome).
    """

    connected: bool = False
    connects: int = 0
    batches_sent: int = 0
    samples_sent: int = 0
    samples_dropped: int = 0
    commands_applied: int = 0
    commands_expired: int = 0
    commands_failed: int = 0
    server_errors: int = 0
    device_id: int | None = None


_AlarmKey = tuple[str, str, int, int]
_LINK_DOWN = (OSError, TimeoutError, ConnectionClosed, InvalidHandshake, InvalidURI, BridgeError)


def _alarm_key(alarm: Alarm) -> _AlarmKey:
    return (alarm.source.value, alarm.bus, alarm.node, alarm.code)


class ServerLink:
    """Connects ``bridge`` to the server at ``url`` (``ws://host:port/api/v1/devices/link``) on a thread.

    Args:
        bridge: a started bridge with a settings client.
        url: the link's WebSocket URL.
        token: the device token shown at registration.
        batch_ms: telemetry batch interval, in ms.
        serial: the device's serial (the server checks it against the token's device), None to skip.
        command_max_age_s: commands older than this are expired, in s.
        clock: monotonic time in s.
    """

    def __init__(
        self,
        bridge: Bridge,
        url: str,
        token: str,
        batch_ms: float = 20.0,
        *,
        serial: str | None = None,
        command_max_age_s: float = COMMAND_MAX_AGE_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.bridge = bridge
        self.url = url
        self.token = token
        self.batch_s = batch_ms / 1000.0
        self.serial = serial
        self.command_max_age_s = command_max_age_s
        self.clock = clock
        self.stats = LinkStats()
        self._reported: dict[_AlarmKey, Alarm] = {}
        self.commands = CommandRunner(lambda: bridge.settings, command_max_age_s, clock)
        self._sequence = 0
        self._lost_timeout_s = DEFAULT_LOST_TIMEOUT_S
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- lifecycle ---------------------------------------------------------------------------------

    def start(self) -> None:
        """Run the link on a daemon thread until ``close()``."""
        if self._thread is not None:
            raise BridgeError("the server link is already running")
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="server-link", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Close the link and wait for the thread."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None:
            thread.join(timeout=5.0)

    def __enter__(self) -> ServerLink:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _run(self) -> None:
        backoff_s = RECONNECT_MIN_S
        failures = 0
        while not self._stop.is_set():
            try:
                self._connect_once()
                backoff_s, failures = RECONNECT_MIN_S, 0
            except _LINK_DOWN as exc:
                failures += 1
                if failures == 1 or failures % 20 == 0:
                    logger.warning("server link down (%s attempts): %r", failures, exc)
            except (ValueError, KeyError, TypeError):  # a server speaking something else: retry later
                failures += 1
                if failures == 1 or failures % 20 == 0:
                    logger.exception("server link: unexpected answer from the server (%s attempts)", failures)
            finally:
                if self.stats.connected:
                    logger.warning("server link lost; the device keeps its settings")
                self.stats.connected = False
            self._drop_samples_for(backoff_s)
            backoff_s = min(2 * backoff_s, RECONNECT_MAX_S)
        logger.info("server link stopped: %s", self.stats)

    def _connect_once(self) -> None:
        with connect(
            self.url,
            additional_headers={DEVICE_TOKEN_HEADER: self.token},
            open_timeout=WELCOME_TIMEOUT_S,
            ping_interval=None,  # keep-alive is the protocol's own ping/pong
            compression=None,
            proxy=None,
            max_size=2**22,
            close_timeout=1.0,
        ) as ws:
            self._serve(ws)

    def _drop_samples_for(self, wait_s: float) -> None:
        deadline = self.clock() + wait_s
        while True:
            self._drop_samples()
            if (
                self._stop.wait(min(self.batch_s, max(0.0, deadline - self.clock())))
                or self.clock() >= deadline
            ):
                return

    def _drop_samples(self) -> None:
        while True:
            _, n = self.bridge.drain(MAX_BATCH_ROWS)
            self.stats.samples_dropped += n
            if n < MAX_BATCH_ROWS:
                return

    # -- one connection ----------------------------------------------------------------------------

    def _serve(self, ws: ClientConnection) -> None:
        self._handshake(ws)
        self._drop_samples()  # stale rows from before the link: the stream starts now
        now = self.clock()
        next_batch_s, next_status_s, next_alarms_s, next_readback_s = now, now, now, now + READBACK_POLL_S
        last_rx_s = now
        while not self._stop.is_set():
            now = self.clock()
            if now >= next_batch_s:
                self._send_batches(ws)
                next_batch_s = max(next_batch_s + self.batch_s, now)
            if now >= next_status_s:
                self._send_status(ws)
                next_status_s = now + STATUS_PERIOD_S
            if now >= next_alarms_s:
                self._send_alarms(ws)
                next_alarms_s = now + ALARM_SCAN_S
            if self.commands.following and now >= next_readback_s:
                for ack in self.commands.followup_acks():
                    self._send(ws, MessageType.ACK, **ack)
                next_readback_s = now + READBACK_POLL_S
            if now - last_rx_s > self._lost_timeout_s:
                raise ServerLinkError(f"nothing from the server for {now - last_rx_s:.1f} s")
            try:
                message = ws.recv(timeout=max(0.0, next_batch_s - self.clock()))
            except TimeoutError:
                continue
            last_rx_s = self.clock()
            if isinstance(message, str):
                self._on_text(ws, message)

    def _handshake(self, ws: ClientConnection) -> None:
        hello = {
            "protocol_version": PROTOCOL_VERSION,
            "serial": self.serial,
            "columns": list(SAMPLE_COLUMNS),
            "rate_hz": SAMPLE_RATE_HZ,
        }
        self._send(ws, MessageType.HELLO, **hello)
        deadline = self.clock() + WELCOME_TIMEOUT_S
        while True:
            text = ws.recv(timeout=max(0.0, deadline - self.clock()))
            message = json.loads(text) if isinstance(text, str) else {}
            if message.get("type") == MessageType.ERROR:
                raise ServerLinkError(f"the server refused the hello: {message.get('error')}")
            if message.get("type") == MessageType.WELCOME:
                break
        self.stats.device_id = int(message["device_id"])
        self._lost_timeout_s = float(message.get("lost_timeout_s", DEFAULT_LOST_TIMEOUT_S))
        self._sequence = 0
        self.stats.connected = True
        self.stats.connects += 1
        logger.info("server link up: device %s (connection %s)", self.stats.device_id, self.stats.connects)

    def _send(self, ws: ClientConnection, message_type: MessageType, /, **fields: Any) -> None:
        ws.send(json.dumps({"type": message_type.value, **fields}, allow_nan=False, default=str))

    def _send_batches(self, ws: ClientConnection) -> None:
        while True:
            rows, n = self.bridge.drain(MAX_BATCH_ROWS)
            if n == 0:
                return
            ws.send(encode_batch(TelemetryBatch(self._sequence, rows[:n])))
            self._sequence += 1
            self.stats.batches_sent += 1
            self.stats.samples_sent += n
            if n < MAX_BATCH_ROWS:
                return

    def _send_status(self, ws: ClientConnection) -> None:
        status = self.bridge.status()
        self._send(
            ws,
            MessageType.STATUS,
            time_s=status.time_s,
            samples_written=status.samples_written,
            overrun_rows=status.overrun_rows,
            lost_syncs=status.lost_syncs,
            malformed_total=sum(status.malformed.values()),
            buses=[
                {"name": b.name, "frames_per_s": b.frames_per_s, "load_fraction": b.load_fraction}
                for b in status.buses
            ],
            nodes=[{"bus": n.bus, "node": n.node, "state": n.state.value} for n in status.nodes],
            active_alarms=len(status.alarms),
            link=asdict(self.stats),
        )

    def _send_alarms(self, ws: ClientConnection) -> None:
        active = {_alarm_key(alarm): alarm for alarm in self.bridge.active_alarms()}
        for key, alarm in active.items():
            if key not in self._reported:
                severity = "critical" if alarm.source is AlarmSource.HEARTBEAT else "warning"
                self._send_alarm(ws, "raised", alarm, severity)
                self._reported[key] = alarm
        for key in [key for key in self._reported if key not in active]:
            self._send_alarm(ws, "cleared", self._reported[key], "info")
            del self._reported[key]

    def _send_alarm(self, ws: ClientConnection, state: str, alarm: Alarm, severity: str) -> None:
        self._send(
            ws,
            MessageType.ALARM,
            state=state,
            code=alarm.code,
            node=alarm.node,
            bus=alarm.bus,
            text=alarm.text,
            severity=severity,
        )

    # -- from the server ---------------------------------------------------------------------------

    def _on_text(self, ws: ClientConnection, text: str) -> None:
        try:
            message = json.loads(text)
            kind = message["type"]
        except (ValueError, KeyError, TypeError):
            self.stats.server_errors += 1
            return
        if kind == MessageType.PING:
            self._send(ws, MessageType.PONG, t=message.get("t"))
        elif kind == MessageType.COMMAND:
            ack, outcome = self.commands.execute(message)
            self._count(outcome)
            self._send(ws, MessageType.ACK, **ack)
        elif kind == MessageType.ERROR:
            self.stats.server_errors += 1
            if self.stats.server_errors % 100 == 1:
                logger.warning("the server refused a message: %s", message.get("error"))

    def _count(self, outcome: Outcome) -> None:
        if outcome is Outcome.APPLIED:
            self.stats.commands_applied += 1
        elif outcome is Outcome.EXPIRED:
            self.stats.commands_expired += 1
        else:
            self.stats.commands_failed += 1
