"""The device bridge's exception root and its few specialisations."""

from __future__ import annotations

from cowalk.errors import CowalkError


class BridgeError(CowalkError):
    """Base of every error the device bridge raises (a ``CowalkError``, so the CLI reports it)."""


class BusSpecError(BridgeError, ValueError):
    """A ``--can`` bus specification that does not name a supported link."""


class SettingRejectedError(BridgeError, ValueError):
    """A setting the bridge refuses before sending anything: outside the device's hard bounds.

    Attributes:
        setting: the setting's name, e.g. ``assistance_right``.
        value: the refused value, in the caller's units.
        low, high: the allowed range, in the same units.
    """

    def __init__(self, setting: str, value: object, low: float, high: float) -> None:
        super().__init__(
            f"{setting} must be within [{low:g}, {high:g}], got {value!r}; nothing was sent to the device"
        )
        self.setting = setting
        self.value = value
        self.low = low
        self.high = high


class SdoError(BridgeError):
    """An SDO transfer to the controller failed.

    Attributes:
        index, subindex: the object the transfer addressed.
        abort_code: the CiA 301 abort code the device sent, or None when it did not answer.
        reason: the abort code's readable text (or what went wrong).
    """

    def __init__(self, index: int, subindex: int, abort_code: int | None, reason: str) -> None:
        code = f"abort 0x{abort_code:08X}: " if abort_code is not None else ""
        super().__init__(f"SDO transfer of 0x{index:04X}:{subindex} failed: {code}{reason}")
        self.index = index
        self.subindex = subindex
        self.abort_code = abort_code
        self.reason = reason


class RecordingError(BridgeError):
    """A CAN recording that cannot be written or replayed."""
