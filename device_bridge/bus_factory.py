"""Open the two leg buses from one ``--can`` specification.

Specifications (``right`` is the DSP's CAN channel 0, ``left`` channel 1, as in ``cowalk.can_layout``):

- ``socketcan:can0,can1``: the real device, one SocketCAN interface per leg (right first), 1 Mbit/s
  (the bit rate is set on the interface with ``ip link``; the bridge cannot set it from user space).
- ``virtual:NAME``: in-process python-can ``virtual`` buses on channels ``NAME-right`` and ``NAME-left``
  (``virtual_channel(NAME, leg)``); the simulated device opens the same channels.
- ``socketcand:HOST:PORT``: the cross-process link hosted by the simulator process, python-can's stock
  ``socketcand`` interface, channel ``can0`` for right and ``can1`` for left. HOST must be a loopback
  address: the link carries unauthenticated device traffic.

Opening the same specification again gives separate handles on the same buses (the recorder and the SDO
client use that).
"""

from __future__ import annotations

import ipaddress
import logging
from dataclasses import dataclass

import can

from cowalk.can_layout import BUSES
from device_bridge.errors import BusSpecError

LEGS = tuple(bus.name for bus in BUSES)
"""Bus names in channel order: ``("right", "left")``."""
SOCKETCAND_CHANNELS = {bus.name: f"can{bus.channel}" for bus in BUSES}
"""Channel of each leg on the socketcand link: right ``can0``, left ``can1``."""
SOCKETCAND_LOGGER = "can.interfaces.socketcand.socketcand"
"""python-can's socketcand client warns each time a TCP read ends mid-frame (hundreds of times a second
at the device's rate); the bridge raises that logger to ERROR when it opens a socketcand link."""
EXPECTED = "expected socketcan:IFACE_RIGHT,IFACE_LEFT, virtual:NAME or socketcand:HOST:PORT"


def virtual_channel(name: str, leg: str) -> str:
    """The python-can ``virtual`` channel of one leg's bus: ``NAME-right`` or ``NAME-left``."""
    return f"{name}-{leg}"


@dataclass(frozen=True)
class BusSpec:
    """A parsed bus specification.

    Attributes:
        interface: python-can interface name (``socketcan``, ``virtual``, ``socketcand``).
        channels: channel per leg, ``{"right": ..., "left": ...}``.
        host: socketcand server address (socketcand only).
        port: socketcand TCP port (socketcand only).
    """

    interface: str
    channels: dict[str, str]
    host: str | None = None
    port: int | None = None


def parse_bus_spec(spec: str) -> BusSpec:
    """Parse a ``--can`` specification.

    Raises:
        BusSpecError: the specification names no supported link, or a socketcand host off loopback.
    """
    kind, sep, rest = spec.partition(":")
    if not sep or not rest:
        raise BusSpecError(f"bad CAN bus specification {spec!r}: {EXPECTED}")
    if kind == "socketcan":
        names = rest.split(",")
        if len(names) != 2 or not all(n.strip() for n in names) or names[0] == names[1]:
            raise BusSpecError(
                f"bad CAN bus specification {spec!r}: socketcan needs two different interfaces, "
                f"right leg first (e.g. socketcan:can0,can1)"
            )
        return BusSpec("socketcan", dict(zip(LEGS, (n.strip() for n in names), strict=True)))
    if kind == "virtual":
        if not rest.replace("-", "").replace("_", "").isalnum():
            raise BusSpecError(f"bad CAN bus specification {spec!r}: virtual:NAME needs a plain name")
        return BusSpec("virtual", {leg: virtual_channel(rest, leg) for leg in LEGS})
    if kind == "socketcand":
        return _parse_socketcand(spec, rest)
    raise BusSpecError(f"bad CAN bus specification {spec!r}: unknown link {kind!r}; {EXPECTED}")


def _parse_socketcand(spec: str, rest: str) -> BusSpec:
    host, sep, port_text = rest.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port_text.isdigit() or not 0 < int(port_text) < 65536:
        raise BusSpecError(f"bad CAN bus specification {spec!r}: socketcand needs HOST:PORT (port 1-65535)")
    if host != "localhost":
        try:
            loopback = ipaddress.ip_address(host).is_loopback
        except ValueError:
            loopback = False
        if not loopback:
            raise BusSpecError(
                f"refusing socketcand host {host!r}: expected a loopback address (127.0.0.1, ::1 or "
                "localhost); the link carries unauthenticated device traffic"
            )
    return BusSpec("socketcand", dict(SOCKETCAND_CHANNELS), host=host, port=int(port_text))


def open_buses(spec: str | BusSpec) -> dict[str, can.BusABC]:
    """Open one bus handle per leg.

    Args:
        spec: a ``--can`` specification (see the module docstring) or a parsed ``BusSpec``.

    Returns:
        ``{"right": bus, "left": bus}``; the caller shuts them down.

    Raises:
        BusSpecError: a bad specification, or an interface that could not be opened (python-can's
            error is chained).
    """
    parsed = parse_bus_spec(spec) if isinstance(spec, str) else spec
    opened: dict[str, can.BusABC] = {}
    try:
        for leg in LEGS:
            opened[leg] = open_bus(parsed, leg)
    except BusSpecError:
        for bus in opened.values():
            bus.shutdown()
        raise
    return opened


def open_bus(spec: str | BusSpec, leg: str) -> can.BusABC:
    """Open one leg's bus handle (``right`` or ``left``); see ``open_buses``."""
    parsed = parse_bus_spec(spec) if isinstance(spec, str) else spec
    if leg not in parsed.channels:
        raise BusSpecError(f"unknown leg {leg!r}: expected one of {', '.join(LEGS)}")
    channel = parsed.channels[leg]
    try:
        if parsed.interface == "virtual":
            return can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        if parsed.interface == "socketcand":
            logging.getLogger(SOCKETCAND_LOGGER).setLevel(logging.ERROR)
            return can.Bus(interface="socketcand", channel=channel, host=parsed.host, port=parsed.port)
        # The interface runs at 1 Mbit/s (BITRATE_BIT_S); SocketCAN sets it with `ip link`, not per socket.
        return can.Bus(interface="socketcan", channel=channel)
    except (can.CanError, OSError, TimeoutError) as exc:
        raise BusSpecError(
            f"could not open the {parsed.interface} bus of the {leg} leg on channel {channel!r}: {exc}"
        ) from exc
