"""``HeavyWork``: the bounded executor and per-user rate limit of the requests users make that cost seconds.

Why a pool of its own: sync routes and ``run_in_threadpool`` share one thread limiter (anyio's default, 40
threads), and so do STOP's handler and the device link's database work. A heavy request that waits there
(for the optimiser's lock, a recording's parse) holds one of those threads, so 150 of them delay STOP by
a minute. Heavy routes are ``async`` and await this executor instead: at most ``workers`` jobs run and at
most ``queue_depth`` more wait; past that a request is refused at once (``ServerBusyError``, 503 with
``Retry-After``) rather than queued without bound. Each user also has a token bucket (``user_burst``
requests at once, refilled at ``user_rate_per_min``): past it, ``RateLimitedError`` (429 with
``Retry-After``), so one user cannot keep the queue full for everyone else.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import TypeVar

import anyio.to_thread

from server.errors import RateLimitedError, ServerBusyError

logger = logging.getLogger(__name__)

T = TypeVar("T")

BUSY_RETRY_AFTER_S = 2.0
"""What a refused request is told to wait before trying again when the queue is full, s."""
LOGIN_CHECK_THREADS = 2
"""Heavy requests whose login is checked at once (on anyio's threads, under a limiter of their own)."""
MAX_BUCKETS = 4096
"""Per-user buckets kept before full (idle) ones are forgotten."""


@dataclass
class _Bucket:
    tokens: float
    updated_s: float


class UserRateLimit:
    """A token bucket per user: ``burst`` requests at once, refilled at ``rate_per_min``.

    Args:
        rate_per_min: requests per minute a user gets back (sustained rate).
        burst: requests a user may make at once (the bucket's size).
        clock: monotonic clock in s (tests move their own).
    """

    def __init__(self, rate_per_min: float, burst: int, clock: Callable[[], float] = time.monotonic) -> None:
        if rate_per_min <= 0.0 or burst < 1:
            raise ValueError(f"a rate limit needs a positive rate and burst, not {rate_per_min}/min, {burst}")
        self._rate_per_s = rate_per_min / 60.0
        self._burst = float(burst)
        self._clock = clock
        self._lock = threading.Lock()
        self._buckets: dict[int, _Bucket] = {}

    def take(self, user_id: int) -> None:
        """Spends one of the user's requests.

        Raises:
            RateLimitedError: the user's bucket is empty; ``retry_after_s`` says when it holds one again.
        """
        now = self._clock()
        with self._lock:
            bucket = self._buckets.get(user_id)
            if bucket is None:
                if len(self._buckets) >= MAX_BUCKETS:
                    self._forget_full(now)
                bucket = self._buckets[user_id] = _Bucket(self._burst, now)
            bucket.tokens = min(self._burst, bucket.tokens + (now - bucket.updated_s) * self._rate_per_s)
            bucket.updated_s = now
            if bucket.tokens < 1.0:
                wait_s = (1.0 - bucket.tokens) / self._rate_per_s
                raise RateLimitedError(
                    f"too many expensive requests: at most {self._burst:g} at once and "
                    f"{self._rate_per_s * 60.0:g} a minute per user",
                    wait_s,
                )
            bucket.tokens -= 1.0

    def _forget_full(self, now: float) -> None:
        full = [
            user
            for user, bucket in self._buckets.items()
            if bucket.tokens + (now - bucket.updated_s) * self._rate_per_s >= self._burst
        ]
        for user in full:
            del self._buckets[user]


async def _finished(future: Future[T]) -> T:
    """The job's result; a request cancelled meanwhile drops a job still waiting, or waits for a running one
    to end (it may use the request's database session, which closes once the request is gone)."""
    wrapped = asyncio.wrap_future(future)
    try:
        return await asyncio.shield(wrapped)
    except asyncio.CancelledError:
        future.cancel()
        with contextlib.suppress(BaseException):
            await wrapped
        raise


class HeavyWork:
    """The executor of heavy requests: ``workers`` threads, ``queue_depth`` more jobs waiting, then 503.

    Args:
        workers: jobs that run at once (threads of their own, named ``heavy-work``).
        queue_depth: jobs that may wait for a worker; one more is refused.
        user_rate_per_min: heavy requests per minute a user gets back.
        user_burst: heavy requests a user may make at once.
        clock: monotonic clock in s for the rate limit.
    """

    def __init__(
        self,
        workers: int,
        queue_depth: int,
        user_rate_per_min: float,
        user_burst: int,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if workers < 1 or queue_depth < 0:
            raise ValueError(f"heavy work needs a worker and a queue depth >= 0: {workers}, {queue_depth}")
        self.workers = workers
        self.capacity = workers + queue_depth
        """Jobs admitted at once (running and waiting)."""
        self.rate_limit = UserRateLimit(user_rate_per_min, user_burst, clock)
        self._login_checks = anyio.CapacityLimiter(LOGIN_CHECK_THREADS)
        self._lock = threading.Lock()
        self._executor: ThreadPoolExecutor | None = None
        self._admitted = 0

    @property
    def in_flight(self) -> int:
        """Jobs admitted and not finished (running or waiting for a worker)."""
        with self._lock:
            return self._admitted

    def submit(self, fn: Callable[..., T], *args: object) -> Future[T]:
        """Queues one job if there is room (no rate limit: callers that are users go through ``run``).

        Returns:
            The job's future.

        Raises:
            ServerBusyError: ``capacity`` jobs are admitted already.
        """
        with self._lock:
            if self._admitted >= self.capacity:
                raise ServerBusyError(
                    f"the server is busy: {self._admitted} expensive requests are running or waiting, the "
                    "most it takes; try again shortly",
                    BUSY_RETRY_AFTER_S,
                )
            self._admitted += 1
            executor = self._running_executor()
        try:
            future = executor.submit(fn, *args)
        except BaseException:
            self._release(None)
            raise
        future.add_done_callback(self._release)
        return future

    def _release(self, _future: Future[T] | None) -> None:
        with self._lock:
            self._admitted -= 1

    async def run(self, fn: Callable[..., T], *args: object, user_id: int | None = None) -> T:
        """Runs one heavy job on a worker and awaits it, holding no thread of the default pool meanwhile.

        Args:
            fn: the blocking work.
            *args: its arguments.
            user_id: whose request it is (spends one of their rate limit's requests); None: no limit.

        Returns:
            What ``fn`` returned (its exception is raised here).

        Raises:
            RateLimitedError: the user made too many heavy requests lately.
            ServerBusyError: the queue is full.
        """
        if user_id is not None:
            self.rate_limit.take(user_id)
        return await _finished(self.submit(fn, *args))

    async def step(self, fn: Callable[..., T], *args: object) -> T:
        """Runs one short step of a request already admitted (an export's next chunk) on a worker.

        The step waits behind the queue like any job but is not counted against it and never refused: a
        download that was let in is not cut halfway.
        """
        with self._lock:
            executor = self._running_executor()
        return await _finished(executor.submit(fn, *args))

    async def check_login(self, fn: Callable[..., T], *args: object) -> T:
        """Runs a heavy request's login check (blocking, short) under a limiter of its own.

        The check comes before the request's rate limit and queue (they need the user), so a burst of heavy
        requests would otherwise queue its checks in the default pool, ahead of STOP's.
        """
        return await anyio.to_thread.run_sync(fn, *args, limiter=self._login_checks)

    def _running_executor(self) -> ThreadPoolExecutor:
        """The workers, started on first use (call with ``_lock`` held)."""
        if self._executor is None:
            self._executor = ThreadPoolExecutor(max_workers=self.workers, thread_name_prefix="heavy-work")
        return self._executor

    def close(self) -> None:
        """Drops the jobs still waiting and lets the workers end with the running ones (the app's shutdown;
        a job submitted later starts new workers)."""
        with self._lock:
            executor, self._executor = self._executor, None
        if executor is not None:
            executor.shutdown(wait=False, cancel_futures=True)
