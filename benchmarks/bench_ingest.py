"""Server ingest and latency over the real device link (uvicorn in a subprocess on 127.0.0.1).

* Ingest: devices streaming 1 kHz samples as fast as they can, with their sessions recording; the figure is
  samples per CPU second of the server process, expressed as devices at 1 kHz per core (aim >= 50).
* Latency: one device paced at 1 kHz in 20 ms batches (as the bridge sends) and one browser on the live
  stream; device sample -> browser message, p50/p99 (aim p99 <= 50 ms; batching and the 50 Hz display
  rate are part of it).
"""

from __future__ import annotations

import json
import os
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np
from websockets.sync.client import connect

from benchmarks.common import free_port, report, serve_in_subprocess
from cowalk.wire import TelemetryBatch, encode_batch
from device_bridge.decoder import SAMPLE_COLUMNS
from server.core.config import Settings
from server.db.database import open_database
from server.services.accounts import create_admin

API = "/api/v1"
PASSWORD = "benchmark password"
INGEST_DEVICES = 4
INGEST_S = 5.0
LATENCY_S = 8.0
BATCH_ROWS = 20


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _setup(base: str, devices: int) -> tuple[dict[str, str], list[tuple[int, str, int]]]:
    """Therapist headers and, per device, (device id, token, running session id)."""
    with httpx.Client(base_url=base, timeout=10.0) as http:
        deadline = time.monotonic() + 30
        while True:
            try:
                admin = http.post(f"{API}/auth/login", json={"username": "admin", "password": PASSWORD})
                break
            except httpx.TransportError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        http.cookies.clear()
        admin_h = {"Authorization": f"Bearer {admin.json()['access_token']}"}
        http.post(
            f"{API}/users",
            headers=admin_h,
            json={"username": "therapist", "password": PASSWORD, "role": "therapist"},
        )
        login = http.post(f"{API}/auth/login", json={"username": "therapist", "password": PASSWORD})
        http.cookies.clear()
        therapist = {"Authorization": f"Bearer {login.json()['access_token']}"}
        patient = http.post(
            f"{API}/patients",
            headers=therapist,
            json={
                "body_mass_kg": 62,
                "height_m": 1.7,
                "paretic_side": "left",
                "gait_speed_min_km_h": 2.0,
                "gait_speed_max_km_h": 4.0,
            },
        ).json()["id"]
        out = []
        for k in range(devices):
            device = http.post(
                f"{API}/devices", headers=admin_h, json={"name": f"d{k}", "serial": f"B-{k}"}
            ).json()
            session = http.post(
                f"{API}/sessions", headers=therapist, json={"patient_id": patient, "device_id": device["id"]}
            ).json()["id"]
            http.post(f"{API}/sessions/{session}/start", headers=therapist)
            out.append((device["id"], device["token"], session))
        return therapist, out


def _device(base_ws: str, token: str, stop: threading.Event, paced: bool) -> None:
    """A device link sending 20-row batches; paced at 1 kHz or as fast as the server takes them."""
    rows = np.zeros((BATCH_ROWS, len(SAMPLE_COLUMNS)))
    i_time = SAMPLE_COLUMNS.index("time_s")
    with connect(f"{base_ws}{API}/devices/link", additional_headers={"X-Device-Token": token}) as ws:
        hello = {"type": "hello", "protocol_version": 1, "columns": list(SAMPLE_COLUMNS), "rate_hz": 1000}
        ws.send(json.dumps(hello))
        ws.recv(timeout=10)
        sequence = 0
        next_s = time.monotonic()
        while not stop.is_set():
            now = time.time()
            rows[:, i_time] = now - (BATCH_ROWS - 1 - np.arange(BATCH_ROWS)) * 1e-3
            ws.send(encode_batch(TelemetryBatch(sequence, rows)))
            sequence += 1
            try:
                while True:  # answer keep-alive pings without blocking
                    message = ws.recv(timeout=0)
                    if isinstance(message, str) and json.loads(message).get("type") == "ping":
                        ws.send(json.dumps({"type": "pong"}))
            except TimeoutError:
                pass
            if paced:
                next_s += BATCH_ROWS * 1e-3
                time.sleep(max(0.0, next_s - time.monotonic()))


def _samples(base: str, headers: dict[str, str], device_ids: list[int]) -> int:
    with httpx.Client(base_url=base, timeout=10.0) as http:
        return sum(http.get(f"{API}/devices/{d}/link", headers=headers).json()["samples"] for d in device_ids)


def run() -> None:
    """Print ingest capacity and sample-to-browser latency."""
    with tempfile.TemporaryDirectory() as tmp:
        data_dir = Path(tmp)
        database = open_database(Settings(data_dir=data_dir))
        with database.session_factory() as db:
            create_admin(db, "admin", PASSWORD)
        database.engine.dispose()
        port = free_port()
        server = serve_in_subprocess(data_dir, port)
        base, base_ws = f"http://127.0.0.1:{port}", f"ws://127.0.0.1:{port}"
        try:
            therapist, devices = _setup(base, INGEST_DEVICES + 1)
            ingest, latency_device = devices[:INGEST_DEVICES], devices[INGEST_DEVICES]
            stop = threading.Event()
            threads = [threading.Thread(target=_device, args=(base_ws, t, stop, False)) for _, t, _ in ingest]
            before, cpu0 = _samples(base, therapist, [d for d, _, _ in ingest]), _cpu_s(server.pid)
            for thread in threads:
                thread.start()
            time.sleep(INGEST_S)
            stop.set()
            for thread in threads:
                thread.join()
            samples = _samples(base, therapist, [d for d, _, _ in ingest]) - before
            cpu = _cpu_s(server.pid) - cpu0
            devices_per_core = samples / cpu / 1000.0 if cpu > 0 else float("inf")
            report(
                "server ingest (recording on)",
                f"{devices_per_core:.1f} dev@1kHz/core",
                ">= 50",
                devices_per_core / 50,
            )
            print(f"    {samples} samples from {INGEST_DEVICES} devices, server CPU {cpu:.2f} s")

            stop = threading.Event()
            _, token, session = latency_device
            sender = threading.Thread(target=_device, args=(base_ws, token, stop, True))
            sender.start()
            delays: list[float] = []
            with connect(f"{base_ws}{API}/sessions/{session}/live", additional_headers=therapist) as browser:
                end = time.monotonic() + LATENCY_S
                while time.monotonic() < end:
                    message = json.loads(browser.recv(timeout=5))
                    if message.get("type") == "telemetry" and message.get("t") is not None:
                        delays.append(time.time() - float(message["t"]))
            stop.set()
            sender.join()
            p50, p99 = (
                (float(np.percentile(delays, q)) * 1e3 for q in (50, 99)) if delays else (float("nan"),) * 2
            )
            report("sample -> browser latency p99", f"{p99:.1f} ms (p50 {p50:.1f})", "<= 50 ms", 50.0 / p99)
            print(f"    {len(delays)} live frames in {LATENCY_S:g} s")
        finally:
            server.terminate()
            server.wait(timeout=20)
