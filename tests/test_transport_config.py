"""zenoh_config: peer mode, no multicast, one-hop gossip, explicit TCP endpoints only."""

import json
import socket

import pytest

from srmr_actors.transport.config import DEFAULT_LISTEN, ephemeral_range, free_port, zenoh_config


def _get(config: object, key: str) -> object:
    return json.loads(config.get_json(key))  # type: ignore[attr-defined]


def test_peer_without_multicast_with_gossip() -> None:
    config = zenoh_config(listen=["tcp/127.0.0.1:7447"], connect=["tcp/127.0.0.1:7448", "tcp/[::1]:7449"])
    assert _get(config, "mode") == "peer"
    assert _get(config, "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert _get(config, "connect/endpoints") == ["tcp/127.0.0.1:7448", "tcp/[::1]:7449"]
    assert _get(config, "scouting/multicast/enabled") is False
    assert _get(config, "scouting/gossip/enabled") is True
    assert _get(config, "scouting/gossip/multihop") is False


def test_a_peer_given_no_listen_endpoint_listens_on_loopback() -> None:
    assert _get(zenoh_config(connect=["tcp/127.0.0.1:7447"]), "listen/endpoints") == [DEFAULT_LISTEN]


@pytest.mark.parametrize(
    ("listen", "connect"),
    [
        (["tcp/localhost:7447"], []),
        (["tcp/127.0.0.1"], []),
        (["udp/127.0.0.1:7447"], []),
        (["tcp/127.0.0.1:70000"], []),
        (["tcp/300.0.0.1:7447"], []),
        (["tcp/::1:7447"], []),
        ([], ["tcp/127.0.0.1:0"]),
        ([], [7447]),
    ],
)
def test_endpoints_must_be_explicit_tcp(listen: list[str], connect: list[str]) -> None:
    with pytest.raises(ValueError, match="tcp/IP:PORT"):
        zenoh_config(listen=listen, connect=connect)


def test_a_bare_str_is_not_a_list_of_endpoints() -> None:
    with pytest.raises(TypeError, match="list"):
        zenoh_config(connect="tcp/127.0.0.1:7447")


def test_free_port_lies_below_the_ephemeral_range_that_outgoing_connections_take_from(tmp_path) -> None:
    low = (ephemeral_range() or (32768, 60999))[0]
    ports = {free_port() for _ in range(20)}
    assert all(10_000 <= p < low for p in ports) and len(ports) > 1  # random, not one fixed port
    for port in ports:  # free: a listener can bind it
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", port))
    assert 1024 <= free_port(ephemeral=(5000, 65535)) <= 65535  # no room below the range: the kernel's pick
    text = tmp_path / "range"
    text.write_text("40000\t50000\n")
    assert ephemeral_range(text) == (40000, 50000)
    assert ephemeral_range(tmp_path / "absent") is None
