"""The RFT driver against the simulated sensor over python-can's virtual bus.

Lockstep rigs (``threaded=False`` with a pump) make every test deterministic; one test runs
the threaded receiver on wall time, and one runs on a real ``vcan0`` link when there is one.
"""

from __future__ import annotations

import itertools
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from bt_insert.cell import ForceTorqueSensor, VirtualClock, WallClock, Wrench
from bt_insert.config import FTSensorConfig
from bt_insert.drivers import rft_protocol as rft
from bt_insert.drivers.rft import RFTCounters, RFTSensor
from bt_insert.errors import DeviceError, InputError
from bt_insert.sim.rft_device import RFTFaults, SimulatedRFT

_channel_numbers = itertools.count()
LOAD = np.array([1.0, -2.0, -3.5, 0.1, 0.2, -0.3])


def _channel() -> str:
    return f"test_rft_driver_{next(_channel_numbers)}"


def _ft_config(**values: Any) -> FTSensorConfig:
    return FTSensorConfig.model_validate({"interface": "virtual", **values})


class Ramp:
    """A wrench source whose every sample is distinct and exactly representable.

    Sample ``k`` reads Fx = k / 50 and Fy = -k / 50 (first frame), Tz = -k / 1000 (second
    frame), so a published wrench tells which sample each of its frames came from.
    """

    def __init__(self) -> None:
        self.count = 0

    def __call__(self) -> np.ndarray:
        self.count += 1
        k = self.count
        return np.array([k / 50, -k / 50, 1.0, 0.0, 0.0, -k / 1000])

    @staticmethod
    def origins(wrench: Wrench) -> tuple[int, int]:
        """Sample indices of the first and of the second frame of ``wrench``."""
        k = round(wrench.force[0] * 50)
        j = round(-wrench.torque[2] * 1000)
        assert wrench.force[1] == -k / 50
        assert wrench.force[2] == 1.0
        assert wrench.torque[0] == 0.0
        assert wrench.torque[1] == 0.0
        return k, j

    @staticmethod
    def index(wrench: Wrench) -> int:
        """Which sample produced ``wrench``; fails when its frames come from two samples."""
        k, j = Ramp.origins(wrench)
        assert k == j
        return k


@dataclass
class Rig:
    """Driver and simulated sensor on one virtual channel, in lockstep virtual time."""

    clock: VirtualClock
    device: SimulatedRFT
    sensor: RFTSensor
    device_bus: can.BusABC
    channel: str

    def cycle(self, dt: float = 0.001) -> None:
        self.clock.advance(dt)
        self.device.step(self.clock.now())
        self.sensor.poll()

    def run(self, seconds: float, dt: float = 0.001) -> None:
        for _ in range(round(seconds / dt)):
            self.cycle(dt)


@dataclass
class RigFactory:
    rigs: list[Rig] = field(default_factory=list)

    def __call__(
        self,
        source: Callable[[], np.ndarray] = lambda: LOAD,
        *,
        model: str = "RFT64-6A01",
        faults: RFTFaults | None = None,
        seed: int = 0,
        **sensor_options: Any,
    ) -> Rig:
        channel = _channel()
        clock = VirtualClock()
        device_bus = can.Bus(interface="virtual", channel=channel)
        device = SimulatedRFT(device_bus, source, model=model, faults=faults, seed=seed)
        sensor_bus = can.Bus(interface="virtual", channel=channel)
        sensor = RFTSensor(
            sensor_bus,
            clock,
            model=model,
            threaded=False,
            pump=lambda: device.step(clock.now()),
            **sensor_options,
        )
        rig = Rig(clock, device, sensor, device_bus, channel)
        self.rigs.append(rig)
        return rig


@pytest.fixture
def make_rig() -> Iterator[RigFactory]:
    factory = RigFactory()
    yield factory
    for rig in factory.rigs:
        rig.sensor.close()
        rig.device_bus.shutdown()


def test_implements_the_cell_protocol(make_rig: RigFactory) -> None:
    rig = make_rig()
    assert isinstance(rig.sensor, ForceTorqueSensor)
    assert rig.sensor.latest() is None
    assert rig.sensor.is_stale()


@pytest.mark.parametrize("rate_hz", [100, 333, 1000])
def test_start_sets_the_rate_and_streams(make_rig: RigFactory, rate_hz: int) -> None:
    rig = make_rig(rate_hz=rate_hz)
    rig.sensor.start()
    assert rig.device.streaming
    assert rig.device.rate_hz == rate_hz
    assert rig.sensor.streaming
    # The start command's reply is the first sample.
    assert rig.sensor.counters.samples == 1
    rig.run(1.0)
    counters = rig.sensor.counters
    assert counters.samples == 1 + rate_hz
    assert counters.frames == 2 * counters.samples + 2  # plus the set-rate reply
    assert (counters.malformed, counters.order_breaks, counters.unknown_ids) == (0, 0, 0)
    latest = rig.sensor.latest()
    assert latest is not None
    assert latest.timestamp == rig.clock.now()
    np.testing.assert_allclose(latest.force, LOAD[:3], atol=0.5 / 50)
    np.testing.assert_allclose(latest.torque, LOAD[3:], atol=0.5 / 1000)
    assert latest.overload == ()
    with pytest.raises(ValueError, match="read-only"):
        latest.force[2] = 0.0


def test_stop_streaming_halts_the_output(make_rig: RigFactory) -> None:
    rig = make_rig()
    rig.sensor.start()
    rig.run(0.05)
    rig.sensor.stop_streaming()
    assert not rig.device.streaming
    assert not rig.sensor.streaming
    samples = rig.sensor.counters.samples
    rig.run(0.05)
    assert rig.sensor.counters.samples == samples
    assert rig.sensor.is_stale()
    rig.sensor.start()
    rig.run(0.01)
    assert rig.sensor.counters.samples == samples + 11


def test_set_rate_only_while_idle(make_rig: RigFactory) -> None:
    rig = make_rig(rate_hz=1000)
    rig.sensor.set_rate(50)
    assert rig.device.rate_hz == 50
    assert rig.sensor.rate_hz == 50
    with pytest.raises(InputError, match="250 Hz"):
        rig.sensor.set_rate(250)
    rig.sensor.start()
    with pytest.raises(DeviceError, match="set output rate is only accepted while idle"):
        rig.sensor.set_rate(100)
    assert rig.device.rate_hz == 50
    rig.run(1.0)
    assert rig.sensor.counters.samples == 51
    # Staleness follows the rate: 5 periods of 20 ms.
    last = rig.sensor.latest()
    assert last is not None
    assert not rig.sensor.is_stale(last.timestamp + 0.099)
    assert rig.sensor.is_stale(last.timestamp + 0.101)


def test_read_once_while_idle(make_rig: RigFactory) -> None:
    source = Ramp()
    rig = make_rig(source)
    first = rig.sensor.read_once()
    rig.clock.advance(0.5)
    second = rig.sensor.read_once()
    assert (Ramp.index(first), Ramp.index(second)) == (1, 2)
    assert (first.timestamp, second.timestamp) == (0.0, 0.5)
    assert rig.sensor.latest() is second
    history = rig.sensor.history
    assert len(history) == 2 and history[0] is first and history[1] is second
    assert not rig.device.streaming
    rig.sensor.start()
    with pytest.raises(DeviceError, match="read once is only accepted while idle"):
        rig.sensor.read_once()


def test_a_sensor_left_streaming_is_stopped_before_idle_only_commands(
    make_rig: RigFactory,
) -> None:
    rig = make_rig()
    leftover = can.Bus(interface="virtual", channel=rig.channel)
    try:
        leftover.send(
            can.Message(arbitration_id=0x64, data=rft.encode_command(0x0B), is_extended_id=False)
        )
    finally:
        leftover.shutdown()
    rig.run(0.01)
    assert rig.device.streaming
    assert rig.sensor.read_once().timestamp == rig.clock.now()
    assert not rig.device.streaming
    rig.sensor.set_rate(20)
    assert rig.device.rate_hz == 20


def test_bias_tares_and_clear_bias_restores(make_rig: RigFactory) -> None:
    load = LOAD.copy()
    rig = make_rig(lambda: load)
    rig.sensor.start()
    rig.run(0.01)
    rig.sensor.bias()
    # No untared sample may pass for a tared one.
    assert rig.sensor.latest() is None
    assert not rig.sensor.is_stale()
    rig.cycle()
    latest = rig.sensor.latest()
    assert latest is not None
    assert latest.force_norm == 0.0
    load[2] -= 1.5
    rig.cycle()
    latest = rig.sensor.latest()
    assert latest is not None
    assert latest.pressing_force == pytest.approx(1.5)
    rig.sensor.clear_bias()
    assert rig.sensor.latest() is None
    rig.cycle()
    latest = rig.sensor.latest()
    assert latest is not None
    np.testing.assert_allclose(latest.force, load[:3], atol=0.01)


def test_bias_works_while_idle_too(make_rig: RigFactory) -> None:
    rig = make_rig()
    rig.sensor.bias()
    assert rig.sensor.read_once().force_norm == 0.0
    rig.sensor.clear_bias()
    np.testing.assert_allclose(rig.sensor.read_once().force, LOAD[:3], atol=0.01)


@pytest.mark.parametrize(
    ("model", "df", "dt"),
    [("RFT40-SA01", 50, 2000), ("RFT80-6A01", 50, 1000), ("RFT80-6A03", 25, 500)],
)
def test_scaling_end_to_end_for_each_model_family(
    make_rig: RigFactory, model: str, df: int, dt: int
) -> None:
    load = np.array([3.0, -1.0, -12.0, 0.5, -0.25, 0.125])
    rig = make_rig(lambda: load, model=model)
    wrench = rig.sensor.read_once()
    np.testing.assert_allclose(wrench.force, np.round(load[:3] * df) / df, rtol=0, atol=1e-12)
    np.testing.assert_allclose(wrench.torque, np.round(load[3:] * dt) / dt, rtol=0, atol=1e-12)


def test_overload_bits_reported_per_axis(make_rig: RigFactory) -> None:
    load = np.array([0.0, 0.0, -700.0, 0.0, 0.0, 0.0])
    rig = make_rig(lambda: load)
    wrench = rig.sensor.read_once()
    assert wrench.overload == ("Fz",)
    assert wrench.force[2] == -32768 / 50
    rig.device.faults = RFTFaults(overload_bits=rft.overload_bits(["Fx", "Ty"]))
    assert rig.sensor.read_once().overload == ("Fx", "Fz", "Ty")


def test_staleness_after_the_configured_periods(make_rig: RigFactory) -> None:
    rig = make_rig(rate_hz=1000, stale_periods=5)
    rig.sensor.start()
    start = rig.clock.now()
    assert not rig.sensor.is_stale()
    assert not rig.sensor.is_stale(start + 0.005)
    assert rig.sensor.is_stale(start + 0.0051)
    rig.clock.advance(0.006)
    assert rig.sensor.is_stale()
    rig.cycle()
    assert not rig.sensor.is_stale()
    rig.device.faults = RFTFaults(silent=True)
    rig.run(0.004)
    assert not rig.sensor.is_stale()
    rig.run(0.002)
    assert rig.sensor.is_stale()


def test_delayed_frames_make_the_data_stale_then_fresh(make_rig: RigFactory) -> None:
    rig = make_rig(stale_periods=5)
    rig.sensor.start()
    rig.device.faults = RFTFaults(delay=1.0, delay_s=0.02)
    stale = []
    for _ in range(40):
        rig.cycle()
        stale.append(rig.sensor.is_stale())
    # Cycle i + 1 runs at (i + 1) ms; the last sample on time came at 0 ms and the next one
    # (due at 1 ms) is released at 21 ms.
    assert not any(stale[:4])
    assert all(stale[5:20])
    assert not any(stale[21:])


def _send_response(bus: can.BusABC, response: bytes, order: tuple[int, ...] = (0, 1)) -> None:
    frames = rft.split_response(response)
    for index in order:
        bus.send(can.Message(arbitration_id=1 + index, data=frames[index], is_extended_id=False))


def test_reassembly_drops_a_reordered_or_broken_sample_and_recovers(make_rig: RigFactory) -> None:
    rig = make_rig()
    sender = can.Bus(interface="virtual", channel=rig.channel)
    samples = [rft.encode_data_response(rft.CMD_START, (k, 0, 0, 0, 0, k), 0) for k in range(1, 8)]
    try:
        _send_response(sender, samples[0])
        _send_response(sender, samples[1], order=(1, 0))  # reordered
        _send_response(sender, samples[2])
        _send_response(sender, samples[3], order=(0,))  # second frame lost
        _send_response(sender, samples[4])
        _send_response(sender, samples[5], order=(1,))  # first frame lost
        _send_response(sender, samples[6])
        rig.sensor.poll()
    finally:
        sender.shutdown()
    # Each fault costs exactly the sample it hit.
    assert [round(w.force[0] * 50) for w in rig.sensor.history] == [1, 3, 5, 7]
    assert [round(w.torque[2] * 1000) for w in rig.sensor.history] == [1, 3, 5, 7]
    assert rig.sensor.counters == RFTCounters(frames=12, samples=4, malformed=2, order_breaks=2)
    # Samples are numbered as decoded: a lost one leaves no gap, the reader saw none of it.
    assert [w.sequence for w in rig.sensor.samples_since(0)] == [1, 2, 3, 4]
    assert [round(w.force[0] * 50) for w in rig.sensor.samples_since(2)] == [5, 7]
    assert rig.sensor.samples_since(4) == []


def test_samples_since_gives_what_the_history_holds_and_shows_the_gap(
    make_rig: RigFactory,
) -> None:
    rig = make_rig(history=3)
    rig.sensor.start()
    for _ in range(10):
        rig.cycle()
    latest = rig.sensor.latest()
    assert latest is not None and latest.sequence == rig.sensor.counters.samples
    held = rig.sensor.samples_since(0)
    assert [w.sequence for w in held] == [latest.sequence - 2, latest.sequence - 1, latest.sequence]
    assert held[-1] is latest
    rig.sensor.bias()
    rig.cycle()
    after = rig.sensor.samples_since(latest.sequence)
    assert [w.sequence for w in after] == [latest.sequence + 1], "a tare does not renumber"


def test_reassembly_under_random_reordering_and_drops(make_rig: RigFactory) -> None:
    source = Ramp()
    rig = make_rig(source, history=5000)
    rig.sensor.start()
    rig.device.faults = RFTFaults(drop=0.05, reorder=0.05)
    rig.run(2.0)
    counters = rig.sensor.counters
    origins = [Ramp.origins(wrench) for wrench in rig.sensor.history]
    assert counters.samples == len(origins)
    # Every frame is accounted for: in a sample, in the set-rate reply of start(), rejected,
    # or a first frame still pending.
    assert (
        0
        <= counters.frames - 2 * (counters.samples + 1) - counters.malformed - counters.order_breaks
        <= 1
    )
    assert counters.order_breaks > 0
    assert counters.malformed > 0
    assert 0.8 * source.count < counters.samples < source.count
    # Samples come out in order. The protocol has no sequence number, so a first frame whose
    # second was lost or sent early pairs with the next sample's early second frame; such a
    # pair is undetectable, but it only ever joins a sample with a later one, and it needs two
    # faults in neighbouring samples.
    firsts = [k for k, _ in origins]
    assert firsts == sorted(set(firsts))
    assert all(j >= k for k, j in origins)
    mixed = sum(k != j for k, j in origins)
    assert mixed < 0.02 * counters.samples


def test_corrupted_frames_are_counted_and_never_published(make_rig: RigFactory) -> None:
    source = Ramp()
    rig = make_rig(source, history=5000)
    rig.sensor.start()
    rig.device.faults = RFTFaults(corrupt=0.1)
    rig.run(1.0)
    counters = rig.sensor.counters
    indices = [Ramp.index(wrench) for wrench in rig.sensor.history]
    assert indices == sorted(set(indices))
    assert counters.malformed > 0
    assert counters.unknown_ids > 0
    assert counters.samples == len(indices) < source.count


def test_from_config_on_the_virtual_bus_sees_every_frame() -> None:
    # Software filters would make a non-blocking drain stop at the first foreign frame.
    channel = _channel()
    sensor = RFTSensor.from_config(
        _ft_config(channel=channel), VirtualClock(), stale_periods=5, threaded=False
    )
    other = can.Bus(interface="virtual", channel=channel)
    try:
        other.send(can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False))
        other.send(can.Message(arbitration_id=0x01, data=bytes(8), is_extended_id=True))
        other.send(can.Message(arbitration_id=0x02, data=bytes(3), is_extended_id=False))
        assert sensor.poll() == 3
        assert sensor.counters == RFTCounters(frames=3, malformed=1, unknown_ids=2)
    finally:
        sensor.close()
        other.shutdown()


def test_unknown_ids_and_odd_frames_are_counted(make_rig: RigFactory) -> None:
    rig = make_rig()
    other = can.Bus(interface="virtual", channel=rig.channel)
    try:
        frames = [
            can.Message(arbitration_id=0x123, data=bytes(8), is_extended_id=False),
            can.Message(arbitration_id=0x01, data=bytes(8), is_extended_id=True),
            can.Message(arbitration_id=0x01, is_remote_frame=True, dlc=8, is_extended_id=False),
            can.Message(arbitration_id=0x01, data=bytes([0x0B]) + bytes(6), is_extended_id=False),
            can.Message(arbitration_id=0x01, data=bytes([0x33]) + bytes(7), is_extended_id=False),
            can.Message(arbitration_id=0x02, data=bytes(8), is_extended_id=False),
        ]
        for frame in frames:
            other.send(frame)
        assert rig.sensor.poll() == len(frames)
        assert rig.sensor.counters == RFTCounters(frames=6, malformed=4, unknown_ids=2)
        assert rig.sensor.latest() is None
        # A stray rate reply is valid but answers nothing.
        first, second = rft.split_response(rft.encode_rate_reply(True))
        other.send(can.Message(arbitration_id=0x01, data=first, is_extended_id=False))
        other.send(can.Message(arbitration_id=0x02, data=second, is_extended_id=False))
        rig.sensor.poll()
        assert rig.sensor.counters.stray_replies == 1
    finally:
        other.shutdown()


def test_silent_sensor_fails_naming_the_command_and_id(make_rig: RigFactory) -> None:
    rig = make_rig(faults=RFTFaults(silent=True))
    with pytest.raises(DeviceError, match=r"set output rate \(command 0x0F sent to CAN id 0x064"):
        rig.sensor.start()
    with pytest.raises(DeviceError, match=r"read once \(command 0x0A sent to CAN id 0x064"):
        rig.sensor.read_once()
    assert not rig.sensor.streaming


def test_lost_reply_is_retried(make_rig: RigFactory) -> None:
    # With a seeded 50 % frame loss, some replies need more than one attempt.
    rig = make_rig(faults=RFTFaults(drop=0.5), seed=2)
    successes = 0
    for _ in range(10):
        try:
            rig.sensor.read_once()
            successes += 1
        except DeviceError:
            pass
    sent = rig.device.samples_sent
    assert successes >= 5
    assert sent > successes


class RejectingRFT(SimulatedRFT):
    """A sensor that answers every set-rate command with "not ok", error code 7."""

    def _queue(self, response: bytes, now: float) -> None:
        if response[0] == rft.CMD_SET_RATE:
            response = rft.encode_rate_reply(False, 7)
        super()._queue(response, now)


def test_rejected_rate_raises_with_the_sensor_error_code() -> None:
    channel = _channel()
    clock = VirtualClock()
    device_bus = can.Bus(interface="virtual", channel=channel)
    device = RejectingRFT(device_bus, lambda: LOAD)
    sensor = RFTSensor(
        can.Bus(interface="virtual", channel=channel),
        clock,
        threaded=False,
        pump=lambda: device.step(clock.now()),
    )
    try:
        with pytest.raises(DeviceError, match=r"rejected output rate 500 Hz.*error code 7"):
            sensor.set_rate(500)
        assert sensor.rate_hz == 1000
    finally:
        sensor.close()
        device_bus.shutdown()


def test_history_is_bounded(make_rig: RigFactory) -> None:
    rig = make_rig(history=10)
    rig.sensor.start()
    rig.run(0.1)
    history = rig.sensor.history
    assert isinstance(history, deque)
    assert len(history) == 10
    assert history[-1] is rig.sensor.latest()
    assert [w.timestamp for w in history] == sorted(w.timestamp for w in history)


def test_close_stops_the_sensor_and_is_idempotent(make_rig: RigFactory) -> None:
    rig = make_rig()
    rig.sensor.start()
    rig.sensor.close()
    rig.device.step(rig.clock.now())
    assert not rig.device.streaming
    rig.sensor.close()
    assert rig.sensor.poll() == 0
    with pytest.raises(DeviceError, match="closed"):
        rig.sensor.start()


def test_invalid_settings_are_rejected() -> None:
    bus = can.Bus(interface="virtual", channel=_channel())
    try:
        with pytest.raises(InputError, match="unknown RFT model"):
            RFTSensor(bus, VirtualClock(), model="RFT00", threaded=False)
        with pytest.raises(InputError, match="not supported"):
            RFTSensor(bus, VirtualClock(), rate_hz=250, threaded=False)
        with pytest.raises(InputError, match="stale_periods"):
            RFTSensor(bus, VirtualClock(), stale_periods=0, threaded=False)
    finally:
        bus.shutdown()
    with pytest.raises(DeviceError, match="cannot open CAN bus interface='nonexistent'"):
        RFTSensor.from_config(_ft_config(interface="nonexistent"), VirtualClock(), stale_periods=5)


def test_config_rejects_unknown_models_and_equal_ids() -> None:
    from bt_insert.config import config_from_dict
    from bt_insert.errors import ConfigError

    with pytest.raises(ConfigError, match=r"cell\.ft\.model: .*unknown RFT model"):
        config_from_dict({"cell": {"ft": {"model": "RFT00"}}})
    with pytest.raises(ConfigError, match=r"cell\.ft\.data_ids"):
        config_from_dict({"cell": {"ft": {"data_ids": [1, 1]}}})


FRAME = st.tuples(
    st.sampled_from([0x01, 0x02, 0x03, 0x64]),
    st.one_of(
        st.binary(max_size=8),
        st.builds(
            lambda echo, rest: bytes([echo]) + rest,
            st.sampled_from([0x0A, 0x0B, 0x0F, 0x00]),
            st.binary(min_size=7, max_size=7),
        ),
    ),
    st.booleans(),
)


@settings(max_examples=60, deadline=None)
@given(st.lists(FRAME, max_size=30))
def test_arbitrary_frames_never_escape_the_receive_path(
    frames: list[tuple[int, bytes, bool]],
) -> None:
    channel = _channel()
    sensor_bus = can.Bus(interface="virtual", channel=channel)
    sender = can.Bus(interface="virtual", channel=channel)
    sensor = RFTSensor(sensor_bus, VirtualClock(), threaded=False)
    try:
        for arbitration_id, data, extended in frames:
            sender.send(
                can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=extended)
            )
        assert sensor.poll() == len(frames)
        counters = sensor.counters
        assert counters.frames == len(frames)
        assert 2 * (counters.samples + counters.stray_replies) <= len(frames)
        assert len(sensor.history) == counters.samples
        for wrench in sensor.history:
            assert np.all(np.abs(wrench.force) <= 32768 / 50)
    finally:
        sensor.close()
        sender.shutdown()


def _serve(device: SimulatedRFT, done: threading.Event) -> threading.Thread:
    def loop() -> None:
        while not done.is_set():
            device.step(time.monotonic())
            done.wait(0.0005)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    return thread


def _threaded_round_trip(sensor_cfg: FTSensorConfig, device_bus: can.BusABC) -> None:
    device = SimulatedRFT(device_bus, lambda: LOAD)
    done = threading.Event()
    server = _serve(device, done)
    sensor = RFTSensor.from_config(sensor_cfg, WallClock(), stale_periods=50)
    try:
        wrench = sensor.read_once()
        np.testing.assert_allclose(wrench.force, LOAD[:3], atol=0.01)
        sensor.start()
        assert device.streaming
        assert sensor.latest() is not None
        sensor.stop_streaming()
        assert not device.streaming
        assert sensor.counters.malformed == 0
    finally:
        sensor.close()
        done.set()
        server.join(timeout=5.0)
    assert not server.is_alive()
    assert not any(thread.name == "rft-receive" for thread in threading.enumerate())


def test_threaded_driver_on_wall_time() -> None:
    channel = _channel()
    device_bus = can.Bus(interface="virtual", channel=channel)
    try:
        _threaded_round_trip(_ft_config(channel=channel), device_bus)
    finally:
        device_bus.shutdown()


@pytest.mark.skipif(not Path("/sys/class/net/vcan0").exists(), reason="no vcan0 link")
def test_socketcan_vcan0() -> None:
    device_bus = can.Bus(interface="socketcan", channel="vcan0")
    try:
        _threaded_round_trip(_ft_config(interface="socketcan", channel="vcan0"), device_bus)
    finally:
        device_bus.shutdown()
