"""Line framing and SerialTracker against scripted command/reply pairs."""

from __future__ import annotations

import math
import socket
import time
from functools import reduce
from pathlib import Path

import pytest
from helpers_protocol import expected_protocol

from drivers.base import BeamBroken, DeviceTimeout, ProtocolError, TrackerIdentity, TrackerStatus
from drivers.lineproto import ChecksumError, checksum, frame, parse_reply, parse_request
from drivers.serial_tracker import SerialTracker, TrackerError

# -- framing ---------------------------------------------------------------------------------


def test_checksum_worked_examples() -> None:
    assert checksum("OK") == "04"  # 0x4F ^ 0x4B
    assert checksum("*IDN?") == "56"
    assert checksum("") == "00"
    text = "MEAS 1234.5678 nan nan 0.0002 10"
    assert checksum(text) == f"{reduce(lambda a, b: a ^ b, text.encode()):02X}"


def test_frame() -> None:
    assert frame("OK") == "OK*04\n"
    assert frame("*IDN?") == "*IDN?*56\n"
    for bad in ("a\nb", "température", "tab\there"):
        with pytest.raises(ValueError):
            frame(bad)


def test_parse_reply_roundtrip_and_line_ends() -> None:
    assert parse_reply("OK*04\n") == "OK"
    assert parse_reply(b"OK*04\r\n") == "OK"
    assert parse_reply("OK*04") == "OK"
    assert parse_reply(frame("ERR 10 beam broken")) == "ERR 10 beam broken"
    assert parse_reply(frame("*IDN?")) == "*IDN?"  # a '*' inside the text is fine


@pytest.mark.parametrize(
    "line",
    [b"OK*05\n", b"OK\n", b"OK*4\n", b"OK*004\n", b"Ok*04\n", b"O\xcbK*04\n", "OK\u00e9*04", b""],
)
def test_parse_reply_rejects_garbled(line: bytes | str) -> None:
    with pytest.raises(ChecksumError):
        parse_reply(line)
    assert issubclass(ChecksumError, ProtocolError)


def test_parse_reply_hex_must_be_upper_case() -> None:
    text = "STAT?"
    value = checksum(text)
    assert any(c in "ABCDEF" for c in value), value  # the example needs a letter
    assert parse_reply(f"{text}*{value}") == text
    with pytest.raises(ChecksumError):
        parse_reply(f"{text}*{value.lower()}")


def test_parse_request_checksum_optional() -> None:
    assert parse_request("*IDN?\n") == "*IDN?"
    assert parse_request("*IDN?*56\n") == "*IDN?"
    assert parse_request("HOME\r\n") == "HOME"
    with pytest.raises(ChecksumError):
        parse_request("*IDN?*57\n")


# -- SerialTracker against scripts -----------------------------------------------------------

IDN = "IDN Acme,LT-1,12345,2.1"
ENV = "ENV 20.125 101300.0 45.50"


def test_identify_exact_bytes() -> None:
    with expected_protocol(SerialTracker, [(b"*IDN?*56\n", IDN)]) as tracker:
        assert tracker.identify() == TrackerIdentity("Acme", "LT-1", "12345", "2.1")


def test_home_and_status() -> None:
    pairs = [("HOME", "OK"), ("STAT?", "STAT 1 0"), ("STAT?", "STAT 0 0")]
    with expected_protocol(SerialTracker, pairs) as tracker:
        tracker.home()
        assert tracker.status() == TrackerStatus(beam_ok=True, ready=False)
        assert tracker.status() == TrackerStatus(beam_ok=False, ready=False)


def test_measure_then_env() -> None:
    pairs = [("MEAS? 10", "MEAS 1234.5678901 nan nan 0.0002 10"), ("ENV?", ENV)]
    before = time.time()
    with expected_protocol(SerialTracker, pairs) as tracker:
        reading = tracker.measure(10)
    assert reading.distance == 1234.5678901
    assert math.isnan(reading.hz) and math.isnan(reading.vt)
    assert (reading.std, reading.samples) == (0.0002, 10)
    assert (reading.temperature, reading.pressure, reading.humidity) == (20.125, 101300.0, 45.5)
    assert before <= reading.timestamp <= time.time()


def test_measure_timeout_grows_with_samples() -> None:
    pairs = [("MEAS? 100", "MEAS 1 2 3 4 100"), ("ENV?", ENV)]
    with expected_protocol(SerialTracker, pairs, timeout=0.5, sample_period=0.01) as tracker:
        tracker.measure(100)
        assert tracker._port.timeouts == [pytest.approx(1.5), 0.5]


def test_the_sample_counts_at_the_protocols_limits() -> None:
    """1 and 100 000 samples are asked as they are (docs/tracker-protocol.md); 0 and 100 001
    are refused before anything is sent (review 7 ST9)."""
    pairs = [("MEAS? 1", "MEAS 1 nan nan 0 1"), ("ENV?", ENV),
             ("MEAS? 100000", "MEAS 1 nan nan 0.0001 100000"), ("ENV?", ENV)]
    with expected_protocol(SerialTracker, pairs, sample_period=1e-9) as tracker:
        assert tracker.measure(1).samples == 1
        assert tracker.measure(100_000).samples == 100_000
        for bad in (0, 100_001):
            with pytest.raises(ValueError, match=r"samples must be 1\.\.100000"):
                tracker.measure(bad)


def test_angles_policy() -> None:
    pairs = [("MEAS? 1", "MEAS 10.0 45.5 90.25 nan 1"), ("ENV?", ENV)]
    with expected_protocol(SerialTracker, pairs, has_angles=False) as tracker:
        reading = tracker.measure(1)
        assert math.isnan(reading.hz) and math.isnan(reading.vt) and math.isnan(reading.std)
    with expected_protocol(SerialTracker, pairs, has_angles=True) as tracker:
        reading = tracker.measure(1)
        assert (reading.hz, reading.vt) == (45.5, 90.25)
    pairs = [("MEAS? 1", "MEAS 10.0 nan nan nan 1")]
    with expected_protocol(SerialTracker, pairs, has_angles=True) as tracker:
        with pytest.raises(ProtocolError, match="angles"):
            tracker.measure(1)


def test_garbled_then_good_is_reasked() -> None:
    good = "MEAS 5.5 nan nan 0.001 3"
    pairs = [
        ("MEAS? 3", b"MEAS 5.6 nan nan 0.001 3*" + checksum(good).encode() + b"\n"),
        ("MEAS? 3", b"MEAS 5.5 nan nan 0.001 3\n"),  # no checksum at all
        ("MEAS? 3", good),
        ("ENV?", ENV),
    ]
    with expected_protocol(SerialTracker, pairs, retries=3) as tracker:
        assert tracker.measure(3).distance == 5.5


def test_garbled_forever_raises_protocol_error() -> None:
    pairs = [("HOME", b"OK*05\n")] * 3
    with expected_protocol(SerialTracker, pairs, retries=2) as tracker:
        with pytest.raises(ProtocolError, match="after 3 attempts"):
            tracker.home()


def test_tracker_reports_garbled_request_err31_is_reasked() -> None:
    pairs = [("STAT?", "ERR 31 bad checksum"), ("STAT?", "STAT 1 1")]
    with expected_protocol(SerialTracker, pairs) as tracker:
        assert tracker.status() == TrackerStatus(True, True)


def test_err_beam_raises_beam_broken_and_skips_env() -> None:
    with expected_protocol(SerialTracker, [("MEAS? 10", "ERR 10 beam broken")]) as tracker:
        with pytest.raises(BeamBroken, match="beam broken"):
            tracker.measure(10)


def test_other_err_raises_tracker_error_with_text() -> None:
    pairs = [("MEAS? 1", "ERR 20 not ready: home first"), ("HOME", "ERR 30 bad command")]
    with expected_protocol(SerialTracker, pairs) as tracker:
        with pytest.raises(TrackerError, match="not ready: home first") as info:
            tracker.measure(1)
        assert (info.value.code, info.value.text) == (20, "not ready: home first")
        with pytest.raises(ProtocolError):
            tracker.home()


def test_malformed_replies_raise_protocol_error() -> None:
    pairs = [
        ("STAT?", "STAT 2 1"),
        ("STAT?", "OK"),
        ("MEAS? 2", "MEAS 1.0 nan nan 0.1 3"),  # sample count does not echo the request
        ("MEAS? 2", "MEAS nan nan nan 0.1 2"),
        ("ENV?", "ENV 20 x 45"),
        ("*IDN?", "IDN a,b,c"),
        ("HOME", "ERR x"),
    ]
    calls = [
        lambda t: t.status(),
        lambda t: t.status(),
        lambda t: t.measure(2),
        lambda t: t.measure(2),
        lambda t: t.environment(),
        lambda t: t.identify(),
        lambda t: t.home(),
    ]
    with expected_protocol(SerialTracker, pairs) as tracker:
        for call in calls:
            with pytest.raises(ProtocolError):
                call(tracker)


def test_silence_raises_device_timeout() -> None:
    pairs = [("STAT?", None), ("STAT?", b"STAT 1")]  # nothing, then a line without LF
    with expected_protocol(SerialTracker, pairs, timeout=0.05) as tracker:
        with pytest.raises(DeviceTimeout, match="no reply"):
            tracker.status()
        with pytest.raises(DeviceTimeout, match="partial"):
            tracker.status()


def test_stale_input_is_flushed_before_each_request() -> None:
    pairs = [
        (None, "STAT 0 0"),  # left over from before we connected
        ("STAT?", "STAT 1 1"),
        (None, "MEAS 99.0 nan nan 0 1"),  # a late reply to some earlier request
        ("MEAS? 1", "MEAS 1.0 nan nan nan 1"),
        ("ENV?", ENV),
    ]
    with expected_protocol(SerialTracker, pairs) as tracker:
        assert tracker.status() == TrackerStatus(True, True)
        assert tracker.measure(1).distance == 1.0


def test_bad_sample_counts_send_nothing() -> None:
    with expected_protocol(SerialTracker, []) as tracker:
        for bad in (0, -1, 100_001):
            with pytest.raises(ValueError):
                tracker.measure(bad)
        with pytest.raises(TypeError):
            tracker.measure(2.0)  # type: ignore[arg-type]


def test_constructor_validation() -> None:
    with pytest.raises(ValueError):
        SerialTracker("loop://", timeout=0)
    with pytest.raises(ValueError):
        SerialTracker("loop://", timeout=math.inf)
    with pytest.raises(ValueError):
        SerialTracker("loop://", retries=-1)


# -- real pyserial URLs ----------------------------------------------------------------------


def test_loop_url_echo_is_not_a_reply() -> None:
    # loop:// echoes the request: a well-formed frame, but not an IDN reply.
    with SerialTracker("loop://", timeout=0.2) as tracker:
        with pytest.raises(ProtocolError, match="expected IDN"):
            tracker.identify()


def test_connection_refused_is_device_timeout() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    tracker = SerialTracker(f"socket://127.0.0.1:{port}", timeout=0.5)
    with pytest.raises(DeviceTimeout, match="cannot open"):
        tracker.identify()
    tracker.close()


def test_documented_examples_carry_valid_checksums() -> None:
    doc = Path(__file__).resolve().parents[1] / "docs" / "tracker-protocol.md"
    lines = [ln[2:] for ln in doc.read_text().splitlines() if ln[:2] in ("> ", "< ")]
    assert len(lines) >= 10
    for line in lines:
        parse_reply(line)
