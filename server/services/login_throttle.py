"""In-memory login throttling: failures per client address, and lockout of names that have no account.

Accounts lock in the database (``User.failed_login_count``, ``User.locked_until``). Two things that table
cannot do are kept here, in bounded memory (one process; lost on restart, which only shortens a wait):

* failures per client address in a sliding window: past ``address_max_failures`` the address gets 429 for
  every name, so one machine can neither guess many passwords nor lock many accounts;
* failures per name that has no account, counted and locked exactly like an account's, so a locked (or
  never locking) name does not tell whether the account exists.
"""

from __future__ import annotations

import threading
from collections import OrderedDict, deque
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import TypeVar

MAX_TRACKED_KEYS = 10_000
"""Addresses, and unknown names, remembered at most (the least recently failed are forgotten first)."""


ValueT = TypeVar("ValueT")


def _forget_oldest(table: OrderedDict[str, ValueT], max_keys: int) -> None:
    while len(table) > max_keys:
        table.popitem(last=False)


@dataclass
class _NameRecord:
    failures: int = 0
    locked_until: datetime | None = None


class LoginThrottle:
    """Failures per client address and per unknown name; thread-safe (logins run on worker threads)."""

    def __init__(
        self,
        *,
        address_max_failures: int,
        address_window: timedelta,
        name_max_failures: int,
        name_lockout: timedelta,
        max_tracked_keys: int = MAX_TRACKED_KEYS,
    ) -> None:
        """Args:
        address_max_failures: failures from one address within ``address_window`` that throttle it.
        address_window: the sliding window of ``address_max_failures``.
        name_max_failures: failures that lock an unknown name (the accounts' ``max_failures``).
        name_lockout: how long an unknown name stays locked (the accounts' ``lockout``).
        max_tracked_keys: addresses, and unknown names, remembered at most.
        """
        self.address_max_failures = address_max_failures
        self.address_window = address_window
        self.name_max_failures = name_max_failures
        self.name_lockout = name_lockout
        self.max_tracked_keys = max_tracked_keys
        self._lock = threading.Lock()
        self._address_failures: OrderedDict[str, deque[datetime]] = OrderedDict()
        self._names: OrderedDict[str, _NameRecord] = OrderedDict()

    def address_retry_after_s(self, address: str, now: datetime) -> float | None:
        """Seconds until ``address`` may try again, or None if it is not throttled."""
        with self._lock:
            failures = self._address_failures.get(address)
            if failures is None:
                return None
            while failures and failures[0] <= now - self.address_window:
                failures.popleft()
            if len(failures) < self.address_max_failures:
                return None
            return (failures[0] + self.address_window - now).total_seconds()

    def record_address_failure(self, address: str, now: datetime) -> None:
        """Count a failed login from ``address``."""
        with self._lock:
            failures = self._address_failures.pop(address, None)
            if failures is None:
                failures = deque(maxlen=self.address_max_failures)
            failures.append(now)
            self._address_failures[address] = failures
            _forget_oldest(self._address_failures, self.max_tracked_keys)

    def unknown_name_retry_after_s(self, name: str, now: datetime) -> float | None:
        """Seconds until the unknown ``name`` is unlocked, or None if it is not locked."""
        with self._lock:
            record = self._names.get(name)
            if record is None or record.locked_until is None or now >= record.locked_until:
                return None
            return (record.locked_until - now).total_seconds()

    def record_unknown_name_failure(self, name: str, now: datetime) -> bool:
        """Count a failed login for the unknown ``name``; True if this failure locks it."""
        with self._lock:
            record = self._names.pop(name, None) or _NameRecord()
            self._names[name] = record
            _forget_oldest(self._names, self.max_tracked_keys)
            record.failures += 1
            if record.failures < self.name_max_failures:
                return False
            record.failures = 0
            record.locked_until = now + self.name_lockout
            return True
