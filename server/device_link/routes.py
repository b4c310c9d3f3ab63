"""The ``/api/v1/devices/link`` WebSocket: a bridge authenticates with its device token, then streams.

Authentication happens before ``accept``: the ``X-Device-Token`` header must name a registered, unrevoked
device, else the handshake is refused with close code 1008 (policy violation; HTTP 403 on the wire).
"""

from __future__ import annotations

import logging

from fastapi import APIRouter, WebSocket
from starlette.concurrency import run_in_threadpool
from starlette.websockets import WebSocketDisconnect

from server.core.config import DEVICE_TOKEN_HEADER
from server.device_link import store
from server.device_link.connection import CLOSE_POLICY, DeviceLink
from server.device_link.supervisor import LinkSupervisor
from server.live.hub import TelemetryHub

logger = logging.getLogger(__name__)

router = APIRouter(tags=["device link"])


@router.websocket("/devices/link")
async def device_link(websocket: WebSocket) -> None:
    """A bridge's link (messages in ``cowalk.link_protocol``, telemetry batches in ``cowalk.wire``)."""
    state = websocket.app.state
    device = await run_in_threadpool(
        store.authenticate, state.session_factory, websocket.headers.get(DEVICE_TOKEN_HEADER)
    )
    if device is None:
        logger.warning("device link refused: missing, unknown or revoked %s", DEVICE_TOKEN_HEADER)
        await websocket.close(code=CLOSE_POLICY, reason=f"send a valid {DEVICE_TOKEN_HEADER} header")
        return
    supervisor: LinkSupervisor = state.device_links
    hub: TelemetryHub = state.hub
    await websocket.accept()
    link = DeviceLink(websocket, device, supervisor, hub, state.session_factory, state.clock)
    try:
        await link.run()
    except (WebSocketDisconnect, RuntimeError, OSError) as error:
        # The peer vanished mid-send; the supervisor's watchdog takes it from here.
        logger.info("device %s link ended: %r", device.serial, error)
