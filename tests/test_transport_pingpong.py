"""The raw round trip (z_ping/z_pong style) between this process and a spawned pong process."""

import multiprocessing

import pytest

from srmr_actors.transport.certs import make_certs
from srmr_actors.transport.config import Tls, free_port
from srmr_actors.transport.pingpong import measure_round_trip

pytestmark = pytest.mark.procs  # every test here starts processes or Zenoh sessions


@pytest.mark.timeout(60)
def test_round_trip_is_positive_and_sane() -> None:
    rt = measure_round_trip(n=300, port=free_port(), warmup=50)
    assert rt.n == 300
    assert 0 < rt.median <= rt.p90 < 0.05, rt
    assert 0 < rt.mean < 0.05, rt
    assert not [p for p in multiprocessing.active_children() if p.name == "srmr-pong"]


@pytest.mark.timeout(60)
def test_round_trip_over_mutual_tls(tmp_path) -> None:
    certs = make_certs(tmp_path, [[0]])
    cert, key = certs.files(certs.role("world"))
    rt = measure_round_trip(n=200, warmup=20, tls=Tls(certs.ca, cert, key))
    assert 0 < rt.median < 0.05, rt


@pytest.mark.parametrize(("n", "warmup"), [(0, 10), (10, -1), (True, 10)])
def test_refuses_bad_counts(n: int, warmup: int) -> None:
    with pytest.raises(ValueError, match="int"):
        measure_round_trip(n=n, warmup=warmup)
