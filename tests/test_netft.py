"""The wrist F/T sensor path: hapticlog.robots.netft against a Net F/T RDT peer on loopback (a real UDP
socket speaking ATI's protocol, as the box does), and franka_fr3 reading it through franky-sim's arm."""

from __future__ import annotations

import socket
import struct
import threading
import time

import numpy as np
import pytest
from test_franka_fr3 import sim  # noqa: F401  (the franky-sim server fixture)

from hapticlog.errors import HapticlogError
from hapticlog.robots.netft import RDT_HEADER, RECORD, NetFT, SensorFault


class RdtPeer:
    """The box's side of the RDT protocol: on a start request, stream records at about 1 kHz to the
    requester until a stop request; `counts` and `status` are what it sends."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.001)
        self.port = self.sock.getsockname()[1]
        self.counts = [0] * 6
        self.status = 0
        self.silent = False
        self._client = None
        self._seq = 0
        self._run = True
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while self._run:
            try:
                data, addr = self.sock.recvfrom(64)
                header, command, _ = struct.unpack(">HHI", data)
                if header == RDT_HEADER:
                    self._client = addr if command == 2 else None
            except TimeoutError:
                pass
            if self._client is not None and not self.silent:
                self._seq += 1
                self.sock.sendto(RECORD.pack(self._seq, self._seq, self.status, *self.counts), self._client)

    def close(self) -> None:
        self._run = False
        self._thread.join(timeout=2)
        self.sock.close()


@pytest.fixture
def peer():
    p = RdtPeer()
    yield p
    p.close()


def test_reads_the_newest_record_scaled_and_refuses_a_bad_status(peer):
    sensor = NetFT("127.0.0.1", peer.port, counts_per_force=1e6, counts_per_torque=2e6)
    sensor.start()
    try:
        peer.counts = [1_000_000, -2_500_000, 3_000_000, 200_000, 0, -400_000]
        time.sleep(0.05)
        assert np.allclose(sensor.read(), [1.0, -2.5, 3.0, 0.1, 0.0, -0.2])
        peer.status = 0x80000000
        time.sleep(0.05)
        with pytest.raises(SensorFault, match="status 0x80000000"):
            sensor.read()
        peer.status, peer.silent = 0, True
        time.sleep(0.1)
        with pytest.raises(SensorFault, match=r"no data for 50 ms; the sensor stopped"):
            sensor.read()
    finally:
        sensor.stop()


def test_a_sensor_that_does_not_answer_is_one_line():
    free = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    free.bind(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()
    with pytest.raises(SensorFault, match=rf"Net F/T at 127.0.0.1:{port}: no data within 0.2 s"):
        NetFT("127.0.0.1", port).start(timeout=0.2)
    with pytest.raises(HapticlogError, match="expected netft:HOST"):
        from hapticlog.robots.factory import make_robot_from_spec

        make_robot_from_spec("franka_fr3", {"host": "127.0.0.1", "table_height": "0.2", "ft_sensor": "ati:1.2.3.4"})


def test_franka_fr3_reads_the_wrist_sensor_world_aligned_and_tared(sim, peer):  # noqa: F811
    from hapticlog.robots.factory import make_robot_from_spec

    peer.counts = [300_000, 0, -700_000, 0, 0, 0]  # an offset before the tare: the sponge's weight, say
    options = {"host": sim.host, "table_height": "0.2", "ft_sensor": f"netft:127.0.0.1:{peer.port}"}
    arm = make_robot_from_spec("franka_fr3", options)
    arm.connect()
    try:
        obs = arm.get_observation()
        assert np.allclose([obs[k] for k in ("fx", "fy", "fz")], 0.0, atol=1e-9)  # tared at connect
        # the table pushes the face-down sponge up: along the sensor's -z, which points at the table
        peer.counts = [300_000, 2_000_000, -5_700_000, 100_000, 0, 0]
        time.sleep(0.05)
        obs = arm.get_observation()
        # face down is 180 degrees about x: sensor x = world x, y and z flip
        assert np.allclose([obs["fx"], obs["fy"], obs["fz"], obs["tx"]], [0.0, -2.0, 5.0, 0.1], atol=1e-3), obs
        peer.silent = True
        time.sleep(0.1)
        with pytest.raises(SensorFault, match="the sensor stopped"):
            arm.get_observation()
    finally:
        arm.disconnect()
