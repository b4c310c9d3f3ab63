"""Decoding scripted 1 kHz traffic of both leg buses into samples, at exact values."""

from __future__ import annotations

import math

import numpy as np
import pytest
from bridge_traffic import LEGS, counter_of, cycle_frames, expected_values, pdo, sync

from cowalk.can_layout import (
    ANGLE_RAD_PER_COUNT,
    CONTROLLER_TPDO1,
    CONTROLLER_TPDO2,
    CONTROLLER_TPDO3,
    DRIVE_A_TPDO,
    DRIVE_A_TPDO2,
    DRIVE_B_TPDO,
    DRIVE_B_TPDO2,
    PRESSURE_N_PER_COUNT,
    PULLEY_NM_PER_PERMILLE,
    PULLEY_RAD_PER_COUNT,
    PULLEY_RAD_S_PER_COUNT,
    TORQUE_NM_PER_COUNT,
)
from cowalk.device import COLUMNS
from device_bridge.bridge import Bridge
from device_bridge.decoder import DEFAULT_SKEW_LIMIT_CYCLES, SAMPLE_COLUMNS, SAMPLE_INDEX

COL = SAMPLE_INDEX
DRIVE_VELOCITY_COLUMNS = [f"{leg}_pulley_{p}_drive_velocity_rad_s" for leg in LEGS for p in "ab"]


def feed_cycles(bridge: Bridge, ks: range, legs: tuple[int, ...] = (0, 1)) -> None:
    for k in ks:
        for leg in legs:
            for msg in cycle_frames(leg, k):
                bridge.feed(LEGS[leg], msg, k * 1e-3)


def drain_all(bridge: Bridge, flush: bool = False) -> np.ndarray:
    if flush:  # one bus only: commit without waiting out the other bus's skew limit
        bridge.decoder.flush()
    rows, n = bridge.drain(1 << 16)
    return rows[:n]


def test_sample_columns_start_with_the_shared_telemetry_columns() -> None:
    assert SAMPLE_COLUMNS[: len(COLUMNS)] == COLUMNS
    assert len(set(SAMPLE_COLUMNS)) == len(SAMPLE_COLUMNS)


def test_extreme_and_negative_counts_decode_to_exact_si_values() -> None:
    bridge = Bridge(None)
    for leg in LEGS:
        bridge.feed(leg, sync(7), 0.0)
    right = [
        pdo(DRIVE_A_TPDO, -(2**31), -32768, 0xFFFF),
        pdo(DRIVE_B_TPDO, 2**31 - 1, 32767, 0),
        pdo(DRIVE_A_TPDO2, -(2**31)),
        pdo(DRIVE_B_TPDO2, 2**31 - 1),
        pdo(CONTROLLER_TPDO1, 32767, -32768, -1, 1),
        pdo(CONTROLLER_TPDO2, -32768, 32767, 65535, 0),
    ]
    for msg in right:
        bridge.feed("right", msg, 0.0)
    bridge.feed("left", pdo(CONTROLLER_TPDO1, -1, -2, -3, -4), 0.0)
    for leg in LEGS:
        bridge.feed(leg, sync(8), 0.001)

    rows = drain_all(bridge)

    assert len(rows) == 1
    row = rows[0]
    assert row[COL["right_pulley_a_angle_rad"]] == -(2**31) * PULLEY_RAD_PER_COUNT
    assert row[COL["right_pulley_a_torque_nm"]] == -32768 * PULLEY_NM_PER_PERMILLE
    assert row[COL["right_pulley_a_statusword"]] == 0xFFFF
    assert row[COL["right_pulley_b_angle_rad"]] == (2**31 - 1) * PULLEY_RAD_PER_COUNT
    assert row[COL["right_pulley_b_torque_nm"]] == 32767 * PULLEY_NM_PER_PERMILLE
    assert row[COL["right_pulley_a_drive_velocity_rad_s"]] == -(2**31) * PULLEY_RAD_S_PER_COUNT
    assert row[COL["right_pulley_b_drive_velocity_rad_s"]] == (2**31 - 1) * PULLEY_RAD_S_PER_COUNT
    assert math.isnan(row[COL["left_pulley_a_drive_velocity_rad_s"]])
    assert row[COL["right_hip_angle_rad"]] == 32767 * ANGLE_RAD_PER_COUNT
    assert row[COL["right_knee_angle_rad"]] == -32768 * ANGLE_RAD_PER_COUNT
    assert row[COL["right_hip_torque_nm"]] == -1 * TORQUE_NM_PER_COUNT
    assert row[COL["right_hip_desired_rad"]] == -32768 * ANGLE_RAD_PER_COUNT
    assert row[COL["right_heel_pressure_n"]] == 65535 * PRESSURE_N_PER_COUNT
    assert row[COL["right_metatarsal_pressure_n"]] == 0.0
    assert row[COL["left_knee_torque_nm"]] == -4 * TORQUE_NM_PER_COUNT
    assert math.isnan(row[COL["left_pulley_a_angle_rad"]])
    assert math.isnan(row[COL["right_wearer_hip_torque_nm"]])
    assert row[COL["sync_counter"]] == 7
    assert row[COL["buses_present"]] == 3


def test_a_second_of_scripted_traffic_decodes_every_cycle_of_both_legs_exactly() -> None:
    bridge = Bridge(None)
    feed_cycles(bridge, range(1001))

    rows = drain_all(bridge)

    assert len(rows) == 1000
    for k in range(1000):
        row = rows[k]
        assert row[COL["cycle"]] == k
        assert row[COL["time_s"]] == k / 1000
        assert row[COL["sync_counter"]] == counter_of(k)
        assert row[COL["buses_present"]] == 3
        expected = {**expected_values(0, k - k % 100), **expected_values(0, k - k % 10)}
        expected |= expected_values(0, k) | expected_values(1, k)
        for name, value in expected.items():
            assert row[COL[name]] == value, (k, name)
        for name in DRIVE_VELOCITY_COLUMNS:  # 100 Hz, only in the rows of the cycles that carry it
            assert (name in expected) == (k % 10 == 5) and math.isnan(row[COL[name]]) != (k % 10 == 5)
    assert bridge.status(1.0).lost_syncs == 0
    assert sum(bridge.status(1.0).malformed.values()) == 0


def test_rows_of_both_buses_merge_by_sync_counter_when_one_bus_is_processed_ahead() -> None:
    bridge = Bridge(None)
    feed_cycles(bridge, range(30), legs=(0,))
    feed_cycles(bridge, range(31), legs=(1,))
    feed_cycles(bridge, range(30, 31), legs=(0,))

    rows = drain_all(bridge)

    assert len(rows) == 30
    assert (rows[:, COL["buses_present"]] == 3).all()
    for k in (0, 17, 29):
        for leg in (0, 1):
            for name, value in expected_values(leg, k).items():
                if not name.startswith(("gait", "torso", "stride", "walking", "assistance", "amplitude")):
                    assert rows[k, COL[name]] == value


def test_a_missing_sync_counter_is_counted_as_a_lost_cycle_of_that_bus() -> None:
    bridge = Bridge(None)
    for k in range(10):
        for leg in (0, 1):
            if leg == 1 and k == 5:
                continue  # the left bus loses cycle 5 (SYNC and its PDOs)
            for msg in cycle_frames(leg, k):
                bridge.feed(LEGS[leg], msg, k * 1e-3)

    rows = drain_all(bridge)

    assert bridge.decoder.lost_syncs == [0, 1]
    assert len(rows) == 9
    assert rows[5, COL["buses_present"]] == 1
    assert math.isnan(rows[5, COL["left_hip_angle_rad"]])
    assert rows[5, COL["right_hip_angle_rad"]] == expected_values(0, 5)["right_hip_angle_rad"]
    assert rows[6, COL["left_hip_angle_rad"]] == expected_values(1, 6)["left_hip_angle_rad"]


def test_the_sync_counter_wrapping_from_240_to_1_loses_nothing() -> None:
    bridge = Bridge(None)
    feed_cycles(bridge, range(235, 250))

    rows = drain_all(bridge)

    assert bridge.decoder.lost_syncs == [0, 0]
    assert rows[:, COL["sync_counter"]].tolist() == [counter_of(k) for k in range(235, 249)]
    assert np.all(np.diff(rows[:, COL["time_s"]]) > 0)


def test_pulley_and_joint_speed_is_the_position_difference_over_the_cycles_between() -> None:
    bridge = Bridge(None)
    positions = [100, 160, 60, None, 2**31 - 10]  # cycle 3 has no drive PDO; then a jump
    for k, pos in enumerate([*positions, 0]):
        bridge.feed("right", sync(k + 1), k * 1e-3)
        if pos is not None and k < len(positions):
            bridge.feed("right", pdo(DRIVE_A_TPDO, pos, 0, 0), k * 1e-3)
            bridge.feed("right", pdo(DRIVE_B_TPDO, -pos, 0, 0), k * 1e-3)
    bridge.feed("right", pdo(CONTROLLER_TPDO1, 0, 0, 0, 0), 0.0)

    rows = drain_all(bridge, flush=True)
    speed = rows[:, COL["right_pulley_a_velocity_rad_s"]]

    assert math.isnan(speed[0])
    assert speed[1] == pytest.approx(60 * PULLEY_RAD_PER_COUNT / 1e-3, rel=1e-12)
    assert speed[2] == pytest.approx(-100 * PULLEY_RAD_PER_COUNT / 1e-3, rel=1e-12)
    assert math.isnan(speed[3])
    assert speed[4] == pytest.approx((2**31 - 10 - 60) * PULLEY_RAD_PER_COUNT / 2e-3, rel=1e-12)
    assert rows[1, COL["right_pulley_b_velocity_rad_s"]] == pytest.approx(-speed[1], rel=1e-12)


def test_int32_position_wraparound_gives_a_small_speed_not_a_huge_one() -> None:
    bridge = Bridge(None)
    for k, pos in enumerate((2**31 - 5, -(2**31) + 5)):
        bridge.feed("right", sync(k + 1), 0.0)
        bridge.feed("right", pdo(DRIVE_A_TPDO, pos, 0, 0), 0.0)
    bridge.feed("right", sync(3), 0.0)

    rows = drain_all(bridge, flush=True)

    assert rows[1, COL["right_pulley_a_velocity_rad_s"]] == pytest.approx(10 * PULLEY_RAD_PER_COUNT / 1e-3)


def test_joint_speed_comes_from_consecutive_joint_angles() -> None:
    bridge = Bridge(None)
    for k, hip in enumerate((1000, 1003, 0)):
        bridge.feed("left", sync(k + 1), 0.0)
        bridge.feed("left", pdo(CONTROLLER_TPDO1, hip, -hip, 0, 0), 0.0)

    rows = drain_all(bridge, flush=True)

    assert rows[1, COL["left_hip_velocity_rad_s"]] == pytest.approx(3 * ANGLE_RAD_PER_COUNT / 1e-3)
    assert rows[1, COL["left_knee_velocity_rad_s"]] == pytest.approx(-3 * ANGLE_RAD_PER_COUNT / 1e-3)


def test_the_drive_velocity_is_kept_in_its_own_cycle_and_not_held_stale() -> None:
    bridge = Bridge(None)
    for k in range(4):
        bridge.feed("right", sync(k + 1), 0.0)
        bridge.feed("right", pdo(DRIVE_A_TPDO, 1000 * k, 0, 0), 0.0)
        if k == 1:
            bridge.feed("right", pdo(DRIVE_A_TPDO2, 123_456), 0.0)
    bridge.feed("right", sync(5), 0.0)

    rows = drain_all(bridge, flush=True)
    drive = rows[:4, COL["right_pulley_a_drive_velocity_rad_s"]]

    assert drive[1] == 123_456 * PULLEY_RAD_S_PER_COUNT
    assert np.isnan(drive[[0, 2, 3]]).all()
    # The pulley velocity channel stays the 1 kHz position difference, drive velocity or not.
    assert rows[1:4, COL["right_pulley_a_velocity_rad_s"]] == pytest.approx(
        [1000 * PULLEY_RAD_PER_COUNT / 1e-3] * 3
    )
    assert bridge.tally.malformed_counts()["repeated_pdo"] == 0


def test_slow_pdos_fill_their_columns_until_the_next_update() -> None:
    bridge = Bridge(None)
    bridge.feed("right", sync(1), 0.0)
    bridge.feed("right", pdo(CONTROLLER_TPDO3, 100, -200, 32768, 0x05, 3), 0.0)
    for c in range(2, 6):
        bridge.feed("right", sync(c), 0.0)
    bridge.feed("right", pdo(CONTROLLER_TPDO3, 101, -201, 32769, 0x06, 4), 0.0)
    bridge.feed("right", sync(6), 0.0)

    rows = drain_all(bridge, flush=True)

    assert rows[:4, COL["torso_angle_rad"]].tolist() == [100 * ANGLE_RAD_PER_COUNT] * 4
    assert rows[:4, COL["gait_phase"]].tolist() == [0.5] * 4
    assert rows[:4, COL["right_stance"]].tolist() == [1.0] * 4
    assert rows[:4, COL["left_stance"]].tolist() == [0.0] * 4
    assert rows[4, COL["stride_count"]] == 4
    assert rows[4, COL["right_stance"]] == 0.0
    assert rows[4, COL["left_stance"]] == 1.0


def test_a_silent_bus_delays_samples_by_the_skew_limit_and_leaves_its_leg_nan() -> None:
    bridge = Bridge(None)
    feed_cycles(bridge, range(1))
    feed_cycles(bridge, range(1, DEFAULT_SKEW_LIMIT_CYCLES + 1), legs=(0,))
    held_back = bridge.decoder.pending_rows
    feed_cycles(bridge, range(DEFAULT_SKEW_LIMIT_CYCLES + 1, DEFAULT_SKEW_LIMIT_CYCLES + 2), legs=(0,))

    rows = drain_all(bridge)

    assert held_back == 0
    assert len(rows) == DEFAULT_SKEW_LIMIT_CYCLES + 1
    assert rows[0, COL["buses_present"]] == 3
    assert (rows[1:, COL["buses_present"]] == 1).all()
    assert np.isnan(rows[1:, COL["left_hip_angle_rad"]]).all()
    assert not np.isnan(rows[1:, COL["right_hip_angle_rad"]]).any()


def test_latest_is_the_newest_sample_and_drain_hands_each_sample_on_once() -> None:
    bridge = Bridge(None)
    assert bridge.latest() is None
    feed_cycles(bridge, range(11))

    latest = bridge.latest()
    first, n1 = bridge.drain(4)
    rest, n2 = bridge.drain(100)
    _, n3 = bridge.drain(100)

    assert latest is not None
    assert latest[COL["cycle"]] == 9
    assert (n1, n2, n3) == (4, 6, 0)
    assert first[:, COL["cycle"]].tolist() == [0, 1, 2, 3]
    assert rest[:, COL["cycle"]].tolist() == [4, 5, 6, 7, 8, 9]


def test_an_undrained_ring_overwrites_the_oldest_samples_and_counts_them() -> None:
    bridge = Bridge(None, capacity_rows=16)
    feed_cycles(bridge, range(41))

    rows, n = bridge.drain(100)

    assert n == 16
    assert bridge.decoder.overrun_rows == 24
    assert rows[:, COL["cycle"]].tolist() == list(range(24, 40))
