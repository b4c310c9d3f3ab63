"""``OrthosisScene``: a loopback-only Viser server drawing the orthosis, and ``Viewer3D``, the app's holder.

Viser's own server has no login and no Origin check, so it binds 127.0.0.1 only; browsers reach it through
the API's proxy (``server.viewer3d.proxy``). The scene follows one device: a hub subscriber whose
``on_samples`` keeps only the newest sample (it runs on the device link's thread and must return at once),
and a worker thread that pushes the poses at most ``UPDATE_RATE_HZ``. ``replay`` animates a recorded
``SampleBlock`` at its recorded pace instead (live samples are ignored meanwhile); ``Viewer3D.replay``
does so with a session's recording (``server.viewer3d.recorded``).
"""

from __future__ import annotations

import asyncio
import logging
import math
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser

from server.live.hub import FloatArray, SampleBlock, TelemetryHub
from server.viewer3d.poses import (
    LEGS,
    PULLEY_A_OFFSET_M,
    PULLEY_B_OFFSET_M,
    PULLEY_C_OFFSET_M,
    Pose,
    SegmentLengths,
    orthosis_poses,
)
from server.viewer3d.recorded import RecordedMotion

logger = logging.getLogger(__name__)

UPDATE_RATE_HZ = 30.0
LOOPBACK = "127.0.0.1"
PULLEY_HIP_RADIUS_M = 0.045
PULLEY_KNEE_RADIUS_M = 0.035
PULLEY_WIDTH_M = 0.02
SEGMENT_SECTION_M = 0.05
TORSO_SIZE_M = (0.14, 0.30, 0.50)
DEFAULT_RATE_HZ = 1000.0

_BONE = (205, 205, 215)
_TORSO = (120, 150, 190)
_PULLEY = (230, 140, 40)
_BELT = (40, 40, 40)


def free_loopback_port() -> int:
    """A port that the OS reports free on 127.0.0.1 right now (Viser moves on if it is taken meanwhile)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind((LOOPBACK, 0))
        port: int = probe.getsockname()[1]
        return port


def cylinder_mesh(radius_m: float, width_m: float, sides: int = 24) -> tuple[FloatArray, np.ndarray]:
    """A closed cylinder whose axis is the local y axis, centred on the origin.

    Args:
        radius_m: radius.
        width_m: length along y.
        sides: facets around the axis.

    Returns:
        ``(vertices (2 sides + 2, 3), faces (4 sides, 3))``.
    """
    theta = np.linspace(0.0, 2.0 * math.pi, sides, endpoint=False)
    ring = np.stack([radius_m * np.cos(theta), np.zeros(sides), radius_m * np.sin(theta)], axis=1)
    near = ring + np.array([0.0, -width_m / 2.0, 0.0])
    far = ring + np.array([0.0, width_m / 2.0, 0.0])
    centres = np.array([[0.0, -width_m / 2.0, 0.0], [0.0, width_m / 2.0, 0.0]])
    vertices = np.concatenate([near, far, centres])
    faces: list[tuple[int, int, int]] = []
    c_near, c_far = 2 * sides, 2 * sides + 1
    for i in range(sides):
        j = (i + 1) % sides
        faces += [(i, j, sides + i), (j, sides + j, sides + i)]
        faces += [(c_near, j, i), (c_far, sides + i, sides + j)]
    return vertices, np.array(faces, dtype=np.int32)


def stop_viser(server: viser.ViserServer, timeout_s: float = 5.0) -> None:
    """Stops a Viser server and closes its event loop, which ``ViserServer.stop`` leaves open.

    Viser (0.2.x) runs its websockets server on a private event loop in a daemon thread; ``stop`` only
    asks it to finish. Waiting for the loop to stop and closing it (after cancelling what is left) frees
    its sockets now instead of leaking them to the garbage collector (``ResourceWarning``).
    """
    server.stop()
    loop: asyncio.AbstractEventLoop | None = getattr(server._websock_server, "_background_event_loop", None)
    if loop is None:
        return
    deadline = time.monotonic() + timeout_s
    while loop.is_running():
        if time.monotonic() > deadline:
            logger.warning("Viser's event loop did not stop within %s s", timeout_s)
            return
        time.sleep(0.005)

    def close_loop() -> None:
        asyncio.set_event_loop(loop)
        pending = asyncio.all_tasks(loop)
        for task in pending:
            task.cancel()
        loop.run_until_complete(asyncio.gather(*pending, return_exceptions=True))
        loop.run_until_complete(loop.shutdown_asyncgens())
        loop.close()
        asyncio.set_event_loop(None)

    # A thread of its own: the caller may be running an event loop (the app's lifespan).
    closer = threading.Thread(target=close_loop, name="viewer3d-viser-close")
    closer.start()
    closer.join(timeout=timeout_s)


class _LatestSample:
    """Hub subscriber that keeps only the newest sample of its device (returns at once)."""

    def __init__(self, on_new: Callable[[], None]) -> None:
        self._lock = threading.Lock()
        self._latest: tuple[tuple[str, ...], FloatArray] | None = None
        self._on_new = on_new

    def on_samples(self, device_id: int, block: SampleBlock) -> None:
        """Keeps the block's last row."""
        if len(block.rows) == 0:
            return
        with self._lock:
            self._latest = (block.columns, block.rows[-1].copy())
        self._on_new()

    def on_event(self, device_id: int, event: dict[str, Any]) -> None:
        """Events do not move the scene."""

    def take(self) -> dict[str, float] | None:
        """The newest sample since the last take, if any."""
        with self._lock:
            latest, self._latest = self._latest, None
        if latest is None:
            return None
        columns, row = latest
        return dict(zip(columns, row.tolist(), strict=True))


class OrthosisScene:
    """A running ``viser.ViserServer`` on 127.0.0.1 drawing the orthosis; ``close`` stops it.

    Args:
        hub: where live samples come from.
        lengths: link lengths (defaults: the model's 0.4 m).
        port: preferred port (None: one the OS reports free); read the actual one from ``port``.
    """

    def __init__(
        self, hub: TelemetryHub, lengths: SegmentLengths | None = None, port: int | None = None
    ) -> None:
        self._hub = hub
        self._lengths = lengths or SegmentLengths.from_parameters()
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._stopping = threading.Event()
        self._live = _LatestSample(self._wake.set)
        self._unsubscribe: Callable[[], None] | None = None
        self._device_id: int | None = None
        self._replay: tuple[SampleBlock, FloatArray, threading.Event] | None = None
        self._replay_start_s = 0.0
        self._server = viser.ViserServer(
            host=LOOPBACK, port=port or free_loopback_port(), label="COWALK-Mobile 2", verbose=False
        )
        self.port: int = self._server.get_port()
        """The port Viser actually bound (it takes the next one when the requested one is busy)."""
        self._nodes: dict[str, Any] = {}
        self.pushes = 0
        """How many pose updates were pushed (for tests and diagnostics)."""
        try:
            self._build()
        except BaseException:
            stop_viser(self._server)
            raise
        self._worker = threading.Thread(target=self._run, name="viewer3d-scene", daemon=True)
        self._worker.start()
        logger.info("3D viewer scene serving on %s:%s", LOOPBACK, self.port)

    @property
    def hub(self) -> TelemetryHub:
        """The hub live samples come from."""
        return self._hub

    @property
    def device_id(self) -> int | None:
        """The device followed live, if any."""
        return self._device_id

    def node(self, name: str) -> Any:
        """The Viser handle of a moving node (names as in ``poses.orthosis_poses``)."""
        return self._nodes[name]

    def _build(self) -> None:
        # Embedded in the session screen's small frame: controls folded away. (Hiding the share button
        # makes Viser 0.2.23's page throw React error #300 when its frame unloads.)
        self._server.gui.configure_theme(control_layout="collapsible", control_width="small")
        scene = self._server.scene
        scene.set_up_direction("+z")
        scene.add_grid("/ground", width=4.0, height=4.0, cell_size=0.25, plane="xy")
        torso = scene.add_frame("/torso", show_axes=False)
        scene.add_box("/torso/body", _TORSO, TORSO_SIZE_M, position=(0.0, 0.0, TORSO_SIZE_M[2] / 2.0))
        self._nodes["torso"] = torso
        hip_pulley = cylinder_mesh(PULLEY_HIP_RADIUS_M, PULLEY_WIDTH_M)
        knee_pulley = cylinder_mesh(PULLEY_KNEE_RADIUS_M, 2.0 * PULLEY_WIDTH_M)
        section = SEGMENT_SECTION_M
        for leg in LEGS:
            side = -1.0 if leg == "right" else 1.0
            for segment, length in (("thigh", self._lengths.thigh_m), ("shank", self._lengths.shank_m)):
                name = f"/{leg}_{segment}"
                self._nodes[f"{leg}_{segment}"] = scene.add_frame(name, show_axes=False)
                scene.add_box(f"{name}/body", _BONE, (section, section, length), position=(0, 0, -length / 2))
            for pulley, mesh, radius in (
                ("a", hip_pulley, PULLEY_HIP_RADIUS_M),
                ("b", hip_pulley, PULLEY_HIP_RADIUS_M),
                ("c", knee_pulley, PULLEY_KNEE_RADIUS_M),
            ):
                name = f"/{leg}_pulley_{pulley}"
                self._nodes[f"{leg}_pulley_{pulley}"] = scene.add_mesh_simple(name, mesh[0], mesh[1], _PULLEY)
                # A spoke, so that the pulley's turning shows.
                spoke = (0.006, PULLEY_WIDTH_M * 1.3, radius)
                scene.add_box(f"{name}/spoke", _BELT, spoke, position=(0.0, 0.0, radius / 2.0))
            # Front and back strands of belts A-C and B-C, in the thigh's frame (hip at the origin).
            knee_y, knee_z = side * PULLEY_C_OFFSET_M, -self._lengths.thigh_m
            strands = [
                [[rim * PULLEY_HIP_RADIUS_M, side * offset, 0], [rim * PULLEY_KNEE_RADIUS_M, knee_y, knee_z]]
                for offset in (PULLEY_A_OFFSET_M, PULLEY_B_OFFSET_M)
                for rim in (1.0, -1.0)
            ]
            self._nodes[f"{leg}_belts"] = scene.add_line_segments(
                f"/{leg}_belts", np.array(strands), _BELT, line_width=3.0
            )
        self.show({})

    def show(self, sample: dict[str, float]) -> None:
        """Moves every node to the pose of one sample (column name -> value) at once."""
        poses: dict[str, Pose] = orthosis_poses(sample, self._lengths)
        with self._server.atomic():
            for name, pose in poses.items():
                handle = self._nodes[name]
                handle.position = pose.position
                handle.wxyz = pose.wxyz
        self.pushes += 1

    def follow(self, device_id: int | None) -> None:
        """Follows one device's live samples (None: none)."""
        with self._lock:
            if self._unsubscribe is not None:
                self._unsubscribe()
                self._unsubscribe = None
            self._device_id = device_id
            if device_id is not None:
                self._unsubscribe = self._hub.subscribe(self._live, device_id)
        logger.info("3D viewer follows device %s", device_id)

    def replay(
        self, samples: SampleBlock, speed: float = 1.0, *, offsets_s: FloatArray | None = None
    ) -> threading.Event:
        """Animates recorded samples at their recorded pace, ignoring live ones meanwhile.

        Args:
            samples: the recording (any layout with the telemetry's column names).
            speed: playback speed factor (1.0: real time).
            offsets_s: when each sample is shown, s from the first (non-decreasing, one per row); None:
                from the ``time_s`` column, else at 1 kHz.

        Returns:
            An event set when the replay has shown its last sample (or was replaced or stopped).

        Raises:
            ValueError: no samples, a speed that is not positive, or offsets that do not fit the rows.
        """
        if speed <= 0.0:
            raise ValueError(f"replay speed must be positive, not {speed}")
        if len(samples.rows) == 0:
            raise ValueError("nothing to replay: the recording has no samples")
        if offsets_s is not None:
            given = np.asarray(offsets_s, dtype=np.float64)
            if given.shape != (len(samples.rows),) or not np.all(np.isfinite(given)):
                raise ValueError(f"expected {len(samples.rows)} finite offsets, got shape {given.shape}")
            if np.any(np.diff(given) < 0.0):
                raise ValueError("replay offsets must not decrease")
            offsets = (given - given[0]) / speed
        elif "time_s" in samples.index:
            times = samples.column("time_s")
            offsets = (times - times[0]) / speed
        else:
            offsets = np.arange(len(samples.rows)) / (DEFAULT_RATE_HZ * speed)
        done = threading.Event()
        with self._lock:
            if self._replay is not None:
                self._replay[2].set()
            self._replay = (samples, offsets, done)
            self._replay_start_s = time.monotonic()
        self._wake.set()
        return done

    def stop_replay(self) -> None:
        """Ends a replay (the scene goes back to the live samples)."""
        with self._lock:
            if self._replay is not None:
                self._replay[2].set()
            self._replay = None

    def _replay_sample(self) -> dict[str, float] | None:
        with self._lock:
            if self._replay is None:
                return None
            samples, offsets, done = self._replay
            elapsed_s = time.monotonic() - self._replay_start_s
        i = int(np.searchsorted(offsets, elapsed_s, side="right")) - 1
        i = max(0, min(i, len(samples.rows) - 1))
        if elapsed_s >= offsets[-1]:
            with self._lock:
                if self._replay is not None and self._replay[2] is done:
                    self._replay = None
            done.set()
        return dict(zip(samples.columns, samples.rows[i].tolist(), strict=True))

    def _run(self) -> None:
        period_s = 1.0 / UPDATE_RATE_HZ
        next_s = time.monotonic()
        while not self._stopping.is_set():
            self._wake.wait(timeout=period_s)
            self._wake.clear()
            now = time.monotonic()
            if now < next_s:
                if self._stopping.wait(next_s - now):
                    break
            try:
                replayed = self._replay_sample()
                live = self._live.take()
                sample = replayed if replayed is not None else (live if self._replay is None else None)
                if sample is not None:
                    self.show(sample)
                    next_s = time.monotonic() + period_s
                    if replayed is not None:
                        self._wake.set()
            except Exception:
                logger.exception("3D viewer scene update failed")
                if self._stopping.wait(1.0):
                    break

    def close(self) -> None:
        """Stops the worker, unsubscribes and stops the Viser server."""
        self._stopping.set()
        self._wake.set()
        self.follow(None)
        self._worker.join(timeout=2.0)
        stop_viser(self._server)
        logger.info("3D viewer scene on port %s stopped", self.port)


@dataclass(frozen=True)
class SessionReplay:
    """A recorded session the scene replays (or replayed).

    Attributes:
        session_id: the session.
        frames: samples shown, in order.
        duration_s: from the first to the last, s.
        done: set once the last sample was shown (or the replay was replaced or the scene stopped).
    """

    session_id: int
    frames: int
    duration_s: float
    done: threading.Event


class Viewer3D:
    """The app's single scene, started on first use (``scene()``) and stopped by ``close``.

    Args:
        hub: the app's telemetry hub.
    """

    def __init__(self, hub: TelemetryHub) -> None:
        self._hub = hub
        self._lock = threading.Lock()
        self._scene: OrthosisScene | None = None
        self._followed: tuple[int, int] | None = None
        self._replay: SessionReplay | None = None

    @property
    def followed(self) -> tuple[int, int] | None:
        """``(session_id, device_id)`` followed, if any."""
        return self._followed

    @property
    def started(self) -> OrthosisScene | None:
        """The scene if it was started."""
        return self._scene

    def scene(self) -> OrthosisScene:
        """The scene, started now if needed (blocking: call it from a worker thread in async code)."""
        with self._lock:
            if self._scene is None:
                self._scene = OrthosisScene(self._hub)
                if self._followed is not None:
                    self._scene.follow(self._followed[1])
            return self._scene

    def follow(self, session_id: int, device_id: int) -> None:
        """Selects the session (and so the device) the scene follows, now or once it starts."""
        with self._lock:
            self._followed = (session_id, device_id)
            if self._scene is not None:
                self._scene.follow(device_id)

    @property
    def replaying(self) -> SessionReplay | None:
        """The latest replay asked for (check ``done`` to see whether it still runs)."""
        return self._replay

    def replay(self, session_id: int, motion: RecordedMotion) -> SessionReplay:
        """Replays a session's recorded motion at its recorded pace, starting the scene if needed.

        Blocking (it may start Viser): call it from a worker thread in async code. Live samples of the
        followed device are ignored until the replay ends; a newer replay replaces this one.
        """
        scene = self.scene()
        done = scene.replay(motion.samples, offsets_s=motion.offsets_s)
        replay = SessionReplay(session_id, motion.frames, motion.duration_s, done)
        with self._lock:
            self._replay = replay
        logger.info(
            "3D viewer replays session %s: %s frames, %.1f s", session_id, replay.frames, replay.duration_s
        )
        return replay

    def close(self) -> None:
        """Stops the scene if it was started (a replay running ends)."""
        with self._lock:
            scene, self._scene = self._scene, None
        if scene is not None:
            scene.close()
        replay = self._replay
        if replay is not None:
            replay.done.set()
