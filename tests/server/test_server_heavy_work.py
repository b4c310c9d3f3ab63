"""Heavy requests run on their own bounded executor: STOP answers while they queue, excess ones get 503/429.

No mocks: the real app through its TestClient; the heavy jobs that block are real jobs on the app's own
``HeavyWork`` executor (its public ``submit``), held on a ``threading.Event`` the test sets.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor

import anyio.to_thread
import httpx
import pytest
from fastapi import FastAPI

from server.core.config import Settings
from server.core.heavy_work import BUSY_RETRY_AFTER_S, HeavyWork, UserRateLimit
from server.errors import RateLimitedError, ServerBusyError
from tests.server.server_helpers import API, Headers, TestClient

WORKERS = 2
QUEUE_DEPTH = 3
BURST = 8
RATE_PER_MIN = 0.6
"""One request back every 100 s: a user past the burst is told to retry after (nearly) 100 s."""
DEFAULT_POOL_THREADS = 2
"""The default thread pool shrunk below the number of heavy requests in flight: if any of them held a
thread of it while waiting, STOP would find none."""
PULLEY_RATIO = f"{API}/design/pulley-ratio"


@pytest.fixture
def settings(settings: Settings) -> Settings:
    return settings.model_copy(
        update={
            "heavy_workers": WORKERS,
            "heavy_queue_depth": QUEUE_DEPTH,
            "heavy_user_burst": BURST,
            "heavy_user_rate_per_min": RATE_PER_MIN,
        }
    )


@pytest.fixture
def release() -> Iterator[threading.Event]:
    """Set to let the blocking jobs end (always set at teardown, so no worker stays blocked)."""
    event = threading.Event()
    yield event
    event.set()


def _wait_until(condition: Callable[[], bool], what: str, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, what
        time.sleep(0.01)


def _block_workers(heavy: HeavyWork, release: threading.Event) -> list[Future[bool]]:
    """Every worker busy with a job that waits for ``release``."""
    started = threading.Barrier(WORKERS + 1)

    def job() -> bool:
        started.wait(timeout=20)
        return release.wait(timeout=60)

    jobs = [heavy.submit(job) for _ in range(WORKERS)]
    started.wait(timeout=20)  # both run (not merely queued)
    return jobs


def _shrink_default_pool(client: TestClient, threads: int) -> None:
    assert client.portal is not None

    def shrink() -> None:
        anyio.to_thread.current_default_thread_limiter().total_tokens = threads

    client.portal.call(shrink)


def _design(client: TestClient, headers: Headers, tau_lim_nm: float) -> httpx.Response:
    return client.get(PULLEY_RATIO, params={"tau_lim_nm": tau_lim_nm}, headers=headers)


def test_stop_answers_while_heavy_requests_fill_the_queue_and_excess_ones_get_503_with_retry_after(
    client: TestClient,
    app: FastAPI,
    viewer_headers: Headers,
    therapist_headers: Headers,
    running_session_id: int,
    release: threading.Event,
) -> None:
    heavy: HeavyWork = app.state.heavy_work
    assert heavy.capacity == WORKERS + QUEUE_DEPTH
    _shrink_default_pool(client, DEFAULT_POOL_THREADS)
    blockers = _block_workers(heavy, release)
    with ThreadPoolExecutor(max_workers=QUEUE_DEPTH + 1) as senders:
        # Distinct parameters: none is answered from the cache; each waits in the queue behind the blockers.
        queued = [senders.submit(_design, client, viewer_headers, 30.0 + i) for i in range(QUEUE_DEPTH)]
        _wait_until(lambda: heavy.in_flight == WORKERS + QUEUE_DEPTH, "the heavy requests were not queued")
        # Waiting for their turn, they hold no database connection either (the pool STOP needs as well).
        assert app.state.engine.pool.checkedout() == 0

        for tau_lim_nm in (40.0, 41.0):
            refused = _design(client, viewer_headers, tau_lim_nm)
            assert refused.status_code == 503, refused.text
            assert refused.headers["Retry-After"] == str(round(BUSY_RETRY_AFTER_S))
            assert "busy" in refused.json()["detail"]

        stop = senders.submit(
            client.post, f"{API}/sessions/{running_session_id}/stop", headers=therapist_headers
        )
        stopped = stop.result(timeout=30)  # generous; a starved pool answers only after the heavy work
        assert stopped.status_code == 200, stopped.text
        assert stopped.json()["state"] == "STOPPED"
        # STOP answered while every heavy request was still queued behind the blocked workers.
        assert not any(request.done() for request in queued)
        assert heavy.in_flight == WORKERS + QUEUE_DEPTH

        release.set()
        answers = [request.result(timeout=60) for request in queued]
    assert [answer.status_code for answer in answers] == [200] * QUEUE_DEPTH
    assert [answer.json()["tau_lim_nm"] for answer in answers] == [30.0 + i for i in range(QUEUE_DEPTH)]
    assert all(job.result(timeout=10) for job in blockers)
    _wait_until(lambda: heavy.in_flight == 0, "the heavy work did not let go of its slots")
    assert _design(client, viewer_headers, 42.0).status_code == 200  # room again


def test_every_heavy_route_runs_on_the_heavy_executor_and_is_refused_when_its_queue_is_full(
    client: TestClient,
    app: FastAPI,
    viewer_headers: Headers,
    session_id: int,
    release: threading.Event,
) -> None:
    heavy: HeavyWork = app.state.heavy_work
    _block_workers(heavy, release)
    waiting = [heavy.submit(release.wait, 60) for _ in range(QUEUE_DEPTH)]
    requests = [
        ("GET", PULLEY_RATIO, None),
        ("GET", f"{API}/sessions/{session_id}/report", None),
        ("GET", f"{API}/sessions/{session_id}/export", None),
        ("POST", f"{API}/viewer3d/follow", {"session_id": session_id}),
        ("POST", f"{API}/viewer3d/replay", {"session_id": session_id}),
        ("GET", f"{API}/viewer3d/sessions/{session_id}/", None),
    ]
    for method, path, body in requests:
        answer = client.request(method, path, json=body, headers=viewer_headers)
        assert answer.status_code == 503, (path, answer.text)
        assert int(answer.headers["Retry-After"]) >= 1
    assert app.state.viewer3d.sessions == []  # no scene was started behind the refusal
    release.set()
    assert all(job.result(timeout=10) for job in waiting)
    _wait_until(lambda: heavy.in_flight == 0, "the heavy work did not let go of its slots")
    assert client.get(f"{API}/sessions/{session_id}/report", headers=viewer_headers).status_code == 404


def test_a_user_past_the_rate_limit_gets_429_with_retry_after_and_other_users_do_not(
    client: TestClient, viewer_headers: Headers, therapist_headers: Headers
) -> None:
    for _ in range(BURST):  # the same (cached) answer: cheap, but still counted
        assert _design(client, viewer_headers, 31.25).status_code == 200
    limited = _design(client, viewer_headers, 31.25)
    assert limited.status_code == 429, limited.text
    # One request comes back every 60 / RATE_PER_MIN s; the bucket emptied a few seconds ago at most.
    period_s = 60.0 / RATE_PER_MIN
    assert period_s - 10.0 <= int(limited.headers["Retry-After"]) <= period_s
    assert _design(client, therapist_headers, 31.25).status_code == 200


class _Clock:
    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


def test_the_rate_limit_gives_back_one_request_per_period_up_to_the_burst() -> None:
    clock = _Clock()
    limit = UserRateLimit(rate_per_min=30.0, burst=2, clock=clock)  # one back every 2 s
    limit.take(1)
    limit.take(1)
    with pytest.raises(RateLimitedError) as refused:
        limit.take(1)
    assert refused.value.retry_after_s == pytest.approx(2.0)
    limit.take(2)  # another user's bucket is their own
    clock.now_s += 1.0
    with pytest.raises(RateLimitedError) as refused:
        limit.take(1)
    assert refused.value.retry_after_s == pytest.approx(1.0)
    clock.now_s += 1.0
    limit.take(1)
    clock.now_s += 3600.0  # a long rest refills up to the burst only
    limit.take(1)
    limit.take(1)
    with pytest.raises(RateLimitedError):
        limit.take(1)


def test_the_executor_admits_workers_plus_queue_depth_and_frees_a_slot_when_a_job_ends() -> None:
    heavy = HeavyWork(workers=1, queue_depth=1, user_rate_per_min=60.0, user_burst=1)
    gate = threading.Event()
    try:
        first, second = heavy.submit(gate.wait, 10), heavy.submit(lambda: "second")
        assert heavy.in_flight == 2
        with pytest.raises(ServerBusyError, match="busy"):
            heavy.submit(lambda: "third")
        gate.set()
        assert first.result(timeout=10) is True and second.result(timeout=10) == "second"
        _wait_until(lambda: heavy.in_flight == 0, "finished jobs kept their slots")
        assert heavy.submit(lambda: 3).result(timeout=10) == 3
        gate.clear()
        running, waiting = heavy.submit(gate.wait, 10), heavy.submit(lambda: "never")
        _wait_until(running.running, "the worker did not take the job")
    finally:
        heavy.close()
        gate.set()
    assert waiting.cancelled() and running.result(timeout=10) is True
    _wait_until(lambda: heavy.in_flight == 0, "closing kept the dropped job's slot")
    try:
        assert heavy.submit(lambda: "after").result(timeout=10) == "after"  # new workers
    finally:
        heavy.close()
