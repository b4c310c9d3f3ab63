"""SDO to the simulated controller: a canopen RemoteNode writes, reads back, and gets exact aborts."""

from __future__ import annotations

from collections.abc import Iterator

import canopen
import pytest
from canopen.sdo.exceptions import SdoAbortedError
from conftest import Listen
from sim_helpers import sdo_download_lockstep

from cowalk import can_layout as lay
from orthosis_sim import CONTROLLER_EDS, DRIVE_EDS, RealtimeRunner, SimulatedDevice, load_object_dictionary


@pytest.fixture
def running(device: SimulatedDevice) -> Iterator[SimulatedDevice]:
    """The device at 1 kHz wall clock, so that blocking SDO clients get answers."""
    runner = RealtimeRunner(device)
    runner.start()
    try:
        yield device
    finally:
        runner.stop()
        assert runner.error is None


@pytest.fixture
def network(running: SimulatedDevice) -> Iterator[canopen.Network]:
    """A canopen network (the bridge's side) on the device's right bus."""
    net = canopen.Network()
    net.connect(interface="virtual", channel=running.channel_of("right"))
    try:
        yield net
    finally:
        net.disconnect()


SDO_TIMEOUT_S = 2.0
"""Generous: the machine may be busy; a healthy answer takes one 1 ms cycle."""


def remote(network: canopen.Network, node_id: int, eds: str) -> canopen.RemoteNode:
    node = network.add_node(node_id, load_object_dictionary(eds, node_id))
    node.sdo.RESPONSE_TIMEOUT = SDO_TIMEOUT_S
    return node


def controller(network: canopen.Network) -> canopen.RemoteNode:
    return remote(network, lay.CONTROLLER_NODE_ID, CONTROLLER_EDS)


def test_assistance_and_gait_period_written_by_sdo_are_requested_and_applied(
    running: SimulatedDevice, network: canopen.Network
) -> None:
    node = controller(network)
    node.sdo[lay.OBJ_ASSISTANCE][1].raw = 500
    node.sdo[lay.OBJ_GAIT_PERIOD].raw = 1600
    assert node.sdo[lay.OBJ_ASSISTANCE][1].raw == 500
    assert node.sdo[lay.OBJ_GAIT_PERIOD].raw == 1600
    first = node.sdo[lay.OBJ_APPLIED][1].raw
    assert 500 < first < 1000  # the DSP ramps at 0.2 /s: no step
    deadline = running.cycle_count + 2000
    while node.sdo[lay.OBJ_APPLIED][3].raw != 1600:  # the period applies at the next heel strike
        assert running.cycle_count < deadline
    # The assistance keeps ramping down (0.2 per mille per ms); the heel strike may come within a few ms.
    deadline = running.cycle_count + 200
    while node.sdo[lay.OBJ_APPLIED][1].raw >= first:
        assert running.cycle_count < deadline
    assert node.sdo[lay.OBJ_APPLIED][2].raw == 1000  # the left leg kept its setting


def test_settings_on_the_left_bus_apply_to_the_same_device(running: SimulatedDevice) -> None:
    net = canopen.Network()
    net.connect(interface="virtual", channel=running.channel_of("left"))
    try:
        controller(net).sdo[lay.OBJ_WALK].raw = 0
        assert running.orthosis.applied_settings().walking is False
    finally:
        net.disconnect()


@pytest.mark.parametrize(
    ("index", "subindex", "value", "code"),
    [
        (lay.OBJ_ASSISTANCE, 1, 1001, 0x06090031),
        (lay.OBJ_GAIT_PERIOD, 0, 4001, 0x06090031),
        (lay.OBJ_GAIT_PERIOD, 0, 899, 0x06090032),
        (lay.OBJ_WALK, 0, 2, 0x06090031),
        (lay.OBJ_FAULT_RESET, 0, 2, 0x06090030),
        (lay.OBJ_APPLIED, 1, 5, 0x06010002),
        (lay.OBJ_DEVICE_STATE, 1, 0, 0x06010002),
    ],
)
def test_refused_writes_abort_with_the_cia_301_code_and_change_nothing(
    running: SimulatedDevice, network: canopen.Network, index: int, subindex: int, value: int, code: int
) -> None:
    node = controller(network)
    before = node.sdo[lay.OBJ_APPLIED][1].raw, node.sdo[lay.OBJ_GAIT_PERIOD].raw, node.sdo[lay.OBJ_WALK].raw
    variable = node.sdo[index] if subindex == 0 else node.sdo[index][subindex]
    with pytest.raises(SdoAbortedError) as refused:
        variable.raw = value
    assert refused.value.code == code
    after = node.sdo[lay.OBJ_APPLIED][1].raw, node.sdo[lay.OBJ_GAIT_PERIOD].raw, node.sdo[lay.OBJ_WALK].raw
    assert after == before
    assert running.orthosis.applied_settings().walking is True


def test_objects_that_do_not_exist_abort_with_0x06020000(network: canopen.Network) -> None:
    node = controller(network)
    with pytest.raises(SdoAbortedError) as refused:
        node.sdo.download(0x2050, 0, b"\x01")
    assert refused.value.code == 0x06020000


def test_drive_b_reports_its_torque_rpdo_mapping_with_the_dummy_first(running: SimulatedDevice) -> None:
    net = canopen.Network()
    net.connect(interface="virtual", channel=running.channel_of("right"))
    try:
        drive_b = remote(net, lay.DRIVE_B_NODE_ID, DRIVE_EDS)
        drive_a = remote(net, lay.DRIVE_A_NODE_ID, DRIVE_EDS)
        assert [drive_b.sdo[0x1600][i].raw for i in (1, 2)] == [0x00030010, 0x60710010]
        assert [drive_a.sdo[0x1600][i].raw for i in (1, 2)] == [0x60710010, 0x00030010]
        assert drive_a.sdo[0x6041].raw == 0x0027
        assert drive_a.sdo[0x6076].raw == lay.MOTOR_RATED_TORQUE_MNM
        with pytest.raises(SdoAbortedError) as refused:
            drive_a.sdo[0x6060].raw = 8
        assert refused.value.code == 0x06090030
    finally:
        net.disconnect()


def test_lockstep_sdo_download_is_answered_in_the_next_cycle_with_exact_bytes(
    device: SimulatedDevice, listen: Listen
) -> None:
    client = listen("right")
    device.run_cycles(5)
    assert sdo_download_lockstep(device, client, lay.OBJ_ASSISTANCE, 2, (300).to_bytes(2, "little")) == 0
    assert (
        sdo_download_lockstep(device, client, lay.OBJ_ASSISTANCE, 2, (1200).to_bytes(2, "little"))
        == 0x06090031
    )
    assert (
        sdo_download_lockstep(device, client, lay.OBJ_ASSISTANCE, 2, (7).to_bytes(4, "little")) == 0x06070010
    )
