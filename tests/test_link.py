"""Connection strings, signing keys and timestamps; connecting to the simulated vehicle."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mbpf_uav.errors import ConnectError
from mbpf_uav.mavlink.link import Endpoint, parse_endpoint
from mbpf_uav.mavlink.signing import SigningConfig, TimestampStore, load_key, now_ticks

KEY = bytes(range(32))


@pytest.mark.parametrize(
    ("url", "kind", "host", "port"),
    [
        ("udpin:127.0.0.1:14550", "udpin", "127.0.0.1", 14550),
        ("udpout:127.0.0.1:14550", "udpout", "127.0.0.1", 14550),
        ("udp:0.0.0.0:14550", "udpin", "0.0.0.0", 14550),
        ("tcp:localhost:5760", "tcp", "localhost", 5760),
        ("udpin://:14540", "udpin", "0.0.0.0", 14540),
        ("udpin://0.0.0.0:14540", "udpin", "0.0.0.0", 14540),
        ("udpout://192.168.1.5:14550", "udpout", "192.168.1.5", 14550),
        ("udp://:14540", "udpin", "0.0.0.0", 14540),
        ("tcp://127.0.0.1:5760", "tcp", "127.0.0.1", 5760),
        ("tcpout://127.0.0.1:5760", "tcp", "127.0.0.1", 5760),
    ],
)
def test_network_spellings_parse_to_one_endpoint(url, kind, host, port):
    ep = parse_endpoint(url)
    assert (ep.kind, ep.host, ep.port) == (kind, host, port)


def test_both_spellings_of_one_address_are_equal():
    assert parse_endpoint("udpout:127.0.0.1:14550") == parse_endpoint("udpout://127.0.0.1:14550")
    assert parse_endpoint("udp:0.0.0.0:14550") == parse_endpoint("udpin:0.0.0.0:14550")


@pytest.mark.parametrize(
    ("url", "device", "baud"),
    [
        ("/dev/ttyACM0", "/dev/ttyACM0", 57600),
        ("/dev/ttyUSB0:921600", "/dev/ttyUSB0", 921600),
        ("serial:///dev/ttyUSB0:115200", "/dev/ttyUSB0", 115200),
        ("serial:///dev/serial/by-id/usb-Hex_ProfiCNC_CubeOrange:57600",
         "/dev/serial/by-id/usb-Hex_ProfiCNC_CubeOrange", 57600),
    ],
)
def test_serial_spellings(url, device, baud):
    ep = parse_endpoint(url)
    assert (ep.kind, ep.host, ep.baud) == ("serial", device, baud)


def test_each_backend_gets_its_own_spelling():
    ep = parse_endpoint("udpout:127.0.0.1:14550")
    assert ep.pymavlink_device == "udpout:127.0.0.1:14550"
    assert ep.mavsdk_url == "udpout://127.0.0.1:14550"
    assert parse_endpoint("tcp:h:5760").mavsdk_url == "tcpout://h:5760"
    ser = parse_endpoint("/dev/ttyUSB0:115200")
    assert ser.pymavlink_device == "/dev/ttyUSB0" and ser.mavsdk_url == "serial:///dev/ttyUSB0:115200"


@pytest.mark.parametrize(
    "url",
    ["", "127.0.0.1:14550", "udpout:127.0.0.1", "udpout::14550", "bogus:1.2.3.4:5",
     "udpin:127.0.0.1:99999", "udpout:127.0.0.1:port", "/dev/ttyUSB0:fast", "tcp://:5760"],
)
def test_bad_strings_name_the_string(url):
    with pytest.raises(ConnectError) as info:
        parse_endpoint(url)
    assert repr(url) in str(info.value) or "connection string" in str(info.value)


@given(st.sampled_from(["udpin", "udpout", "tcp"]), st.integers(1, 65535),
       st.sampled_from(["127.0.0.1", "10.0.0.2", "localhost"]))
def test_round_trip_through_str(kind, port, host):
    ep = Endpoint(kind=kind, host=host, port=port)
    assert parse_endpoint(str(ep)) == ep
    assert parse_endpoint(ep.mavsdk_url) == ep


def test_key_as_hex_and_as_files(tmp_path):
    assert load_key(KEY.hex()) == KEY
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY)
    assert load_key(str(raw)) == KEY
    hexfile = tmp_path / "hex.key"
    hexfile.write_text(KEY.hex().upper() + "\n")
    assert load_key(str(hexfile)) == KEY


def test_bad_keys_are_refused(tmp_path):
    with pytest.raises(ConnectError, match="neither"):
        load_key("abcd")
    short = tmp_path / "short.key"
    short.write_bytes(b"x" * 10)
    with pytest.raises(ConnectError, match="10 bytes"):
        load_key(str(short))
    with pytest.raises(ConnectError, match="32 bytes"):
        SigningConfig(key=b"x" * 31)
    with pytest.raises(ConnectError, match="link id"):
        SigningConfig(key=KEY, link_id=256)


def test_timestamp_never_goes_backwards_even_when_the_clock_does(tmp_path):
    store = TimestampStore(SigningConfig(key=KEY, state_dir=tmp_path))
    first = store.start(clock_s=1_800_000_000.0)
    store.save(first + 5000)  # what a run used up
    second = store.start(clock_s=1_700_000_000.0)  # the clock stepped back a lot
    assert second > first + 5000
    assert store.last() == second
    store.save(second - 10)  # an older value never overwrites a newer one
    assert store.last() == second


def test_timestamps_are_per_key(tmp_path):
    a = TimestampStore(SigningConfig(key=KEY, state_dir=tmp_path))
    b = TimestampStore(SigningConfig(key=bytes(32), state_dir=tmp_path))
    assert a.path != b.path
    a.save(10**15)
    assert b.last() == 0


def test_now_ticks_counts_10us_since_2015():
    assert now_ticks(clock_s=1420070400.0) == 0
    assert now_ticks(clock_s=1420070401.0) == 100_000
