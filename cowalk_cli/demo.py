"""``cowalk demo``: the main job on one machine: server, simulated orthosis, bridge and link, on loopback.

It creates (or re-keys) the demo therapist and the simulated device, adds a demo patient when there is none,
starts the server with uvicorn, the simulated COWALK-Mobile 2 in real time on in-process virtual CAN buses,
the device bridge and its link to the server, prints the URLs and the demo login, and runs until Ctrl-C.
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import sys
import threading
import time
from pathlib import Path
from types import FrameType

import uvicorn
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from cowalk.simulator.orthosis import SimulationConfig
from device_bridge.bridge import Bridge
from device_bridge.server_link import ServerLink
from orthosis_sim import RealtimeRunner, SimulatedDevice
from server.core.clock import utc_now
from server.core.config import Settings
from server.db.models import PareticSide, Patient, User
from server.db.repositories import DeviceRepository
from server.main import create_app
from server.schemas.patients import PatientCreate
from server.services.accounts import create_demo_therapist
from server.services.devices import register_device, rekey_device
from server.services.patients import create_patient

DEMO_SERIAL = "SIM-0001"
DEMO_DEVICE_NAME = "Simulated COWALK-Mobile 2"
STARTUP_TIMEOUT_S = 30.0


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``demo`` to the root parser."""
    demo = subparsers.add_parser(
        "demo", help="server + simulated orthosis + bridge on loopback (the main job)"
    )
    demo.add_argument("--host", default="127.0.0.1", help="address to serve on (default 127.0.0.1)")
    demo.add_argument("--port", type=int, default=8000, help="port (default 8000; 0 picks a free one)")
    demo.add_argument("--data-dir", type=Path, default=Path("data"), help="data folder (default ./data)")
    demo.add_argument("--seed", type=int, default=0, help="seed of the simulated wearer")
    demo.set_defaults(handler=run_demo)


def _prepare(session_factory: sessionmaker[Session]) -> tuple[str, str, str]:
    """Demo therapist, device token and a demo patient: ``(username, password, device token)``."""
    with session_factory() as db:
        username, password = create_demo_therapist(db)
        device = DeviceRepository(db).by_serial(DEMO_SERIAL)
        if device is None:
            _, token = register_device(db, utc_now, None, DEMO_DEVICE_NAME, DEMO_SERIAL)
        else:
            token = rekey_device(db, utc_now, None, device.id)
        if db.scalar(select(Patient.id).limit(1)) is None:
            therapist = db.scalar(select(User).where(User.username == username))
            assert therapist is not None
            create_patient(
                db,
                utc_now,
                therapist,
                PatientCreate(
                    body_mass_kg=62.0,
                    height_m=1.70,
                    paretic_side=PareticSide.LEFT,
                    gait_speed_min_km_h=2.0,
                    gait_speed_max_km_h=4.5,
                ),
            )
    return username, password, token


def run_demo(args: argparse.Namespace) -> int:
    """Run everything until Ctrl-C (or SIGTERM)."""
    settings = Settings(data_dir=args.data_dir)
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    app = create_app(settings)
    username, password, token = _prepare(app.state.session_factory)

    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.bind((args.host, args.port))
    port = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(app, ws="websockets-sansio", log_level="warning", lifespan="on"))
    server_thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    server_thread.start()
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.05)

    prefix = f"cowalk-demo-{os.getpid()}"
    device = SimulatedDevice.on_virtual_buses(prefix, SimulationConfig(seed=args.seed))
    runner = RealtimeRunner(device)
    runner.start()
    bridge = Bridge.open(f"virtual:{prefix}")
    bridge.start()
    link = ServerLink(bridge, f"ws://{args.host}:{port}/api/v1/devices/link", token, serial=DEMO_SERIAL)
    link.start()

    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    base = f"http://{args.host}:{port}"
    print(f"COWALK demo running. Server: {base}/api/v1 (API docs: {base}/docs)", flush=True)
    print(f"URL {base}", flush=True)
    print(f"LOGIN {username} {password}", flush=True)
    print(
        f"Device {DEMO_SERIAL} (simulated, real time) linked; data in {settings.data_dir}/. Ctrl-C stops.",
        flush=True,
    )
    try:
        while not stop.wait(0.5):
            if not server_thread.is_alive():
                print("cowalk: error: the server stopped", file=sys.stderr)
                return 1
    finally:
        link.close()
        bridge.stop()
        bridge.close()
        runner.stop()
        device.close()
        server.should_exit = True
        server_thread.join(timeout=10.0)
        sock.close()
    return 0
