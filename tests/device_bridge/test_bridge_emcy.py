"""EMCY frames become alarms with plain-language text; an error reset clears that node's alarms."""

from __future__ import annotations

from bridge_traffic import emcy, frame

from cowalk.can_layout import EMCY_DRIVE_OVER_TEMPERATURE, EMCY_FALL_DETECTED, EMCY_TEXT
from device_bridge.alarms import AlarmSource
from device_bridge.bridge import Bridge
from device_bridge.emcy import code_class, emcy_text


def test_an_emcy_frame_becomes_an_alarm_with_its_code_register_and_text() -> None:
    bridge = Bridge(None)
    bridge.feed("right", frame(0x082, bytes.fromhex("1043 09 0102030405")), 1.5)

    (alarm,) = bridge.active_alarms()

    assert alarm.code == EMCY_DRIVE_OVER_TEMPERATURE == 0x4310
    assert (alarm.node, alarm.bus, alarm.register, alarm.time_s) == (2, "right", 0x09, 1.5)
    assert alarm.manufacturer == bytes.fromhex("0102030405")
    assert alarm.text == EMCY_TEXT[0x4310]
    assert alarm.source is AlarmSource.EMCY


def test_an_unknown_code_gets_a_generic_text_naming_its_cia_301_class() -> None:
    assert code_class(0x3210) == "voltage inside the device"
    assert code_class(0x5530) == "device hardware"
    assert code_class(0xFF7A) == "device-specific"
    assert code_class(0x0A00) == "unclassified"
    assert emcy_text(0x3210, 3) == (
        "Drive B reported a voltage inside the device error (code 0x3210); call the device engineer."
    )


def test_an_error_reset_clears_the_alarms_of_that_node_only() -> None:
    bridge = Bridge(None)
    bridge.feed("left", emcy(2, EMCY_DRIVE_OVER_TEMPERATURE), 0.0)
    bridge.feed("left", emcy(2, 0x2310), 0.1)
    bridge.feed("left", emcy(1, EMCY_FALL_DETECTED), 0.2)
    bridge.feed("right", emcy(2, EMCY_DRIVE_OVER_TEMPERATURE), 0.3)
    before = len(bridge.active_alarms())

    bridge.feed("left", emcy(2, 0x0000), 0.4)

    after = {(a.bus, a.node, a.code) for a in bridge.active_alarms()}
    assert before == 4
    assert after == {("left", 1, EMCY_FALL_DETECTED), ("right", 2, EMCY_DRIVE_OVER_TEMPERATURE)}


def test_the_same_emcy_repeated_keeps_one_active_alarm() -> None:
    bridge = Bridge(None)
    for i in range(5):
        bridge.feed("right", emcy(1, EMCY_FALL_DETECTED), i * 0.01)

    assert len(bridge.active_alarms()) == 1
    assert bridge.alarms.raised_total == 1


def test_an_emcy_frame_shorter_than_8_bytes_is_counted_as_wrong_dlc_and_raises_nothing() -> None:
    bridge = Bridge(None)
    bridge.feed("right", frame(0x081, bytes.fromhex("1043 09")), 0.0)

    assert bridge.active_alarms() == ()
    assert bridge.tally.malformed_counts()["wrong_dlc"] == 1
