"""The lossy link (:mod:`mavlink_bridge.relay`) over real loopback UDP: a "vehicle" socket sends
numbered datagrams through the relay to a "station" socket and back; what arrives is set
against the settings and against the relay's own counts."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from mavlink_bridge.relay import Impairment, Relay, parse_impairment

N = 2000


def _socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    s.bind(("127.0.0.1", 0))
    return s


@pytest.fixture
def ends():
    station, vehicle = _socket(), _socket()
    try:
        yield station, vehicle
    finally:
        station.close()
        vehicle.close()


def payload(i: int) -> bytes:
    """Datagram ``i``: its number and bytes that depend on it (any change shows)."""
    rng = np.random.default_rng(i)
    return i.to_bytes(4, "big") + rng.bytes(int(rng.integers(8, 280)))


def receive(sock: socket.socket, quiet: float = 0.25, expect: int | None = None) -> list[tuple[float, bytes, tuple]]:
    """Everything until ``quiet`` seconds pass with nothing (or ``expect`` datagrams came):
    (monotonic time, bytes, sender)."""
    sock.settimeout(quiet)
    out = []
    while expect is None or len(out) < expect:
        try:
            data, addr = sock.recvfrom(65536)
        except socket.timeout:
            return out
        out.append((time.monotonic(), data, addr))
    return out


def send_all(sock: socket.socket, to: tuple, n: int = N, gap: float = 0.0) -> list[float]:
    sent = []
    for i in range(n):
        sent.append(time.monotonic())
        sock.sendto(payload(i), to)
        if gap:
            time.sleep(gap)
    return sent


def through(settings: Impairment, ends, *, seed: int = 1, n: int = N, gap: float = 0.0, direction: str = "down"):
    """``n`` datagrams one way through a relay; (received, send times, relay stats)."""
    station, vehicle = ends
    kwargs = {direction: settings}
    with Relay(station.getsockname(), seed=seed, **kwargs) as relay:
        if direction == "down":
            sent = send_all(vehicle, relay.address, n, gap)
            got = receive(station)
        else:
            vehicle.sendto(b"hello", relay.address)  # the relay learns the vehicle
            hello = receive(station, 0.5, 1)
            assert [d for _, d, _ in hello] == [b"hello"]
            sent = send_all(station, hello[0][2], n, gap)
            got = receive(vehicle)
    return got, sent, relay.stats


def numbers(got) -> list[int]:
    return [int.from_bytes(d[:4], "big") for _, d, _ in got]


def test_a_clean_relay_passes_every_datagram_unchanged_in_order(ends) -> None:
    got, _, stats = through(Impairment(), ends, n=500)
    assert [d for _, d, _ in got] == [payload(i) for i in range(500)]
    s = stats["down"]
    assert (s["received"], s["delivered"], s["dropped"], s["out_of_order"]) == (500, 500, 0, 0)
    assert s["bytes_in"] == s["bytes_out"] == sum(len(payload(i)) for i in range(500))


@pytest.mark.parametrize("direction", ["down", "up"])
def test_loss_rate_is_the_setting_and_the_counts_are_what_arrived(ends, direction) -> None:
    got, _, stats = through(Impairment(loss=0.2), ends, direction=direction)
    s = stats[direction]
    assert s["received"] == N
    assert s["delivered"] == len(got) == N - s["dropped"]
    assert abs(s["dropped"] / N - 0.2) < 0.03  # binomial: 3.4 standard deviations
    assert all(d == payload(i) for i, (_, d, _) in zip(numbers(got), got))  # byte for byte
    assert numbers(got) == sorted(numbers(got))  # loss alone keeps the order
    other = stats["up" if direction == "down" else "down"]
    assert other["dropped"] == 0  # the other direction has its own (clean) settings


def test_the_same_seed_drops_the_same_datagrams_and_another_seed_others(ends) -> None:
    first = set(numbers(through(Impairment(loss=0.3), ends, seed=7, n=600)[0]))
    again = set(numbers(through(Impairment(loss=0.3), ends, seed=7, n=600)[0]))
    other = set(numbers(through(Impairment(loss=0.3), ends, seed=8, n=600)[0]))
    assert first == again
    assert first != other


def test_delays_are_within_delay_and_delay_plus_jitter_and_spread_over_it(ends) -> None:
    delay, jitter = 0.05, 0.1
    got, sent, stats = through(Impairment(delay=delay, jitter=jitter), ends, n=400)
    assert sorted(numbers(got)) == list(range(400))
    late = np.array([t - sent[i] for i, (t, _, _) in zip(numbers(got), got)])
    assert late.min() >= delay - 1e-3  # never early
    assert np.percentile(late, 10) < delay + 0.3 * jitter  # and spread across the jitter
    assert np.percentile(late, 90) > delay + 0.7 * jitter
    s = stats["down"]
    assert s["delay_min"] >= delay - 1e-3 and s["delay_max"] >= delay + 0.7 * jitter
    # sent all at once, jittered: many leave behind a later one, and the relay counted exactly those
    order = numbers(got)
    inversions = int(np.sum(np.array(order[1:]) < np.maximum.accumulate(order)[:-1]))
    assert inversions > 50 and s["out_of_order"] == inversions


def test_time_scale_turns_run_seconds_into_wall_seconds(ends) -> None:
    station, vehicle = ends
    with Relay(station.getsockname(), down=Impairment(delay=0.4), time_scale=4.0) as relay:
        t = time.monotonic()
        vehicle.sendto(payload(0), relay.address)
        got = receive(station, 1.0, 1)
    assert len(got) == 1
    assert got[0][0] - t >= 0.1 - 1e-3  # 0.4 run seconds at 4x: 0.1 wall seconds
    assert 0.4 - 1e-3 <= relay.stats["down"]["delay_min"]  # counted in run seconds


def test_duplicates_are_exact_copies_at_the_set_rate(ends) -> None:
    got, _, stats = through(Impairment(duplicate=0.25, jitter=0.02), ends)
    s = stats["down"]
    seen = numbers(got)
    twice = [i for i in set(seen) if seen.count(i) == 2]
    assert sorted(set(seen)) == list(range(N)) and max(seen.count(i) for i in set(seen)) == 2
    assert len(twice) == s["duplicated"] and abs(s["duplicated"] / N - 0.25) < 0.04
    assert s["delivered"] == len(got) == N + s["duplicated"]
    assert all(d == payload(int.from_bytes(d[:4], "big")) for _, d, _ in got)


def test_reordering_swaps_a_datagram_with_the_next_one(ends) -> None:
    got, _, stats = through(Impairment(reorder=0.2), ends, n=600, gap=0.0005)
    s = stats["down"]
    order = numbers(got)
    assert sorted(order) == list(range(600))  # nothing lost, nothing made up
    late = [k for k, i in enumerate(order) if k and i < order[k - 1]]
    assert len(late) == s["reordered"] == s["out_of_order"]
    assert all(order[k - 1] == order[k] + 1 for k in late)  # held back behind exactly the next one
    assert 0.1 < s["reordered"] / 600 < 0.25  # p / (1 + p) of datagrams: a held one lets the next pass


def test_each_direction_has_its_own_settings(ends) -> None:
    station, vehicle = ends
    with Relay(station.getsockname(), up=Impairment(loss=1.0), down=Impairment()) as relay:
        for i in range(50):
            vehicle.sendto(payload(i), relay.address)
        got = receive(station, 0.2)
        for _, data, addr in got:
            station.sendto(data, addr)
        back = receive(vehicle, 0.2)
    assert numbers(got) == list(range(50)) and back == []
    assert relay.stats["up"]["dropped"] == relay.stats["up"]["received"] == 50


def test_every_vehicle_has_its_own_address_at_the_station_and_replies_go_back_to_it(ends) -> None:
    station, first = ends
    second = _socket()
    try:
        with Relay(station.getsockname()) as relay:
            first.sendto(b"one", relay.address)
            second.sendto(b"two", relay.address)
            got = {d: addr for _, d, addr in receive(station, 0.2)}
            assert got[b"one"] != got[b"two"]
            station.sendto(b"to one", got[b"one"])
            station.sendto(b"to two", got[b"two"])
            assert [d for _, d, _ in receive(first, 0.2, 1)] == [b"to one"]
            assert [(d, a) for _, d, a in receive(second, 0.2, 1)] == [(b"to two", relay.address)]
    finally:
        second.close()


def test_only_loopback_and_sane_settings() -> None:
    with pytest.raises(ValueError, match="loopback"):
        Relay(("192.168.1.10", 14550))
    with pytest.raises(ValueError, match="loopback"):
        Relay(("127.0.0.1", 14550), listen=("0.0.0.0", 0))
    with pytest.raises(ValueError, match="probability"):
        Impairment(loss=1.5)
    with pytest.raises(ValueError, match="seconds"):
        Impairment(jitter=-0.1)
    assert parse_impairment("loss=0.3, jitter=0.05", Impairment(delay=0.01)) == Impairment(0.3, 0.01, 0.05)
    with pytest.raises(ValueError, match="KEY=VALUE"):
        parse_impairment("lose=0.3")


def test_the_relay_process_prints_its_port_and_writes_its_counts_on_sigterm(tmp_path, ends) -> None:
    import json

    station, vehicle = ends
    stats = tmp_path / "relay.json"
    proc = subprocess.Popen([sys.executable, "-m", "mavlink_bridge.relay", "--gcs", "127.0.0.1:%d" % station.getsockname()[1],
                             "--down", "loss=0.5", "--seed", "3", "--stats", str(stats)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    try:
        first = proc.stdout.readline().split()
        assert proc.stdout.readline().strip() == "ready"
        port = int(first[1].rpartition(":")[2])
        for i in range(400):
            vehicle.sendto(payload(i), ("127.0.0.1", port))
        got = receive(station, 0.5)
        proc.terminate()
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
    counts = json.loads(stats.read_text())
    assert counts["down"]["received"] == 400 and counts["down"]["delivered"] == len(got)
    assert abs(counts["down"]["loss_rate"] - 0.5) < 0.1 and counts["settings"]["down"]["loss"] == 0.5


def test_the_relay_process_refuses_a_remote_address_in_one_line() -> None:
    proc = subprocess.run([sys.executable, "-m", "mavlink_bridge.relay", "--gcs", "10.1.2.3:14550"],
                          capture_output=True, text=True, timeout=30)
    assert proc.returncode == 2
    assert proc.stderr.strip().startswith("error:") and "loopback" in proc.stderr and "Traceback" not in proc.stderr
