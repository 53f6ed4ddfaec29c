"""Delay/loss shim: flag parsing, seeded reproducibility, loss rate, per-link independence."""

import numpy as np
import pytest

from srmr_actors.streams import sample_delay
from srmr_actors.transport.shim import ExpDelay, FixedDelay, QuantileDelay, Shim, UniformDelay, parse_delay


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        ("0", FixedDelay(0.0)),
        ("2ms", FixedDelay(0.002)),
        ("500us", FixedDelay(0.0005)),
        ("1.5s", FixedDelay(1.5)),
        (" 0ms ", FixedDelay(0.0)),
        ("uniform:1ms:5ms", UniformDelay(0.001, 0.005)),
        ("uniform:2ms:2ms", UniformDelay(0.002, 0.002)),
        ("exp:2ms", ExpDelay(0.002)),
        ("quantiles:0.1ms,0.1ms,2ms", QuantileDelay((0.0001, 0.0001, 0.002))),
    ],
)
def test_parse_delay(spec: str, expected: object) -> None:
    assert parse_delay(spec) == expected


@pytest.mark.parametrize(
    "spec",
    [
        "",
        "5",
        "2",
        "-1ms",
        "2 ms",
        "2MS",
        "1e3ms",
        "ms",
        "inf s",
        "nan",
        "uniform:5ms:1ms",
        "uniform:1ms",
        "uniform:1ms:2ms:3ms",
        "exp:0",
        "exp:0ms",
        "exp",
        "normal:1ms:2ms",
        "2ms:3ms",
        "quantiles:1ms",
        "quantiles:2ms,1ms",
        "quantiles:1ms,,2ms",
        "quantiles:" + ",".join(["1ms"] * 102),
    ],
)
def test_parse_delay_refuses(spec: str) -> None:
    with pytest.raises(ValueError, match="delay"):
        parse_delay(spec)


def test_parse_delay_wants_a_str() -> None:
    with pytest.raises(TypeError, match="str"):
        parse_delay(0.002)  # type: ignore[arg-type]


def test_a_measured_distribution_draws_between_its_quantiles_as_the_compiled_engine_does() -> None:
    d = parse_delay("quantiles:0.2ms,0.5ms,0.6ms,4ms")
    rng, twin = np.random.default_rng(8), np.random.default_rng(8)
    draws = np.array([d.sample(rng) for _ in range(30000)])
    assert np.array_equal(draws, [sample_delay(*d.code, d.table, twin.random()) for _ in range(30000)])
    assert draws.min() >= 0.0002 and draws.max() <= 0.004
    np.testing.assert_allclose([(draws <= 0.0005).mean(), (draws <= 0.0006).mean()], [1 / 3, 2 / 3], atol=0.01)
    assert abs(draws.mean() - d.mean_s) < 0.02 * d.mean_s and d.mean_s == pytest.approx((0.7 + 1.1 + 4.6) / 6e3)


def _draws(shim: Shim, n: int, link: tuple[int, int] | None = None) -> list[float | None]:
    return [shim.draw(link) for _ in range(n)]


def test_same_seed_same_fates_other_seed_other_fates() -> None:
    def fates(seed: int) -> list[float | None]:
        return _draws(Shim(parse_delay("exp:2ms"), 0.2, np.random.default_rng(seed), per_link=False), 200)

    assert fates(7) == fates(7)
    assert fates(7) != fates(8)


def test_loss_rate_and_delay_ranges() -> None:
    shim = Shim(parse_delay("uniform:1ms:5ms"), 0.3, np.random.default_rng(1), per_link=False)
    fates = _draws(shim, 20000)
    delays = [d for d in fates if d is not None]
    assert abs(1 - len(delays) / len(fates) - 0.3) < 0.02
    assert 0.001 <= min(delays) and max(delays) <= 0.005
    exp = _draws(Shim(parse_delay("exp:2ms"), 0.0, np.random.default_rng(2), per_link=False), 20000)
    assert None not in exp and abs(np.mean(exp) - 0.002) < 0.0001  # type: ignore[arg-type]
    assert set(_draws(Shim(parse_delay("3ms"), 0.0, np.random.default_rng(3), per_link=False), 10)) == {0.003}
    assert set(_draws(Shim(parse_delay("0"), 1.0, np.random.default_rng(3), per_link=False), 10)) == {None}


def test_loss_does_not_shift_surviving_delays() -> None:
    def fates(loss: float) -> list[float | None]:
        return _draws(
            Shim(parse_delay("uniform:0ms:10ms"), loss, np.random.default_rng(5), per_link=False), 500
        )

    lossless, lossy = fates(0.0), fates(0.5)
    survivors = [i for i, d in enumerate(lossy) if d is not None]
    assert 150 < len(survivors) < 350
    assert [lossy[i] for i in survivors] == [lossless[i] for i in survivors]


def test_per_link_streams_do_not_depend_on_other_traffic() -> None:
    def shim() -> Shim:
        return Shim(
            parse_delay("exp:1ms"), 0.1, np.random.default_rng(np.random.SeedSequence(42)), per_link=True
        )

    alone = _draws(shim(), 100, (0, 1))
    busy, mixed = shim(), []
    for _ in range(100):
        busy.draw((1, 0))
        busy.draw((-1, 3))
        mixed.append(busy.draw((0, 1)))
    assert mixed == alone
    other = _draws(shim(), 100, (1, 0))
    assert other != alone
    assert _draws(shim(), 100, (-1, 0)) != _draws(shim(), 100, (0, -1))


def test_per_link_needs_a_link() -> None:
    shim = Shim(parse_delay("1ms"), 0.0, np.random.default_rng(0), per_link=True)
    with pytest.raises(ValueError, match="link"):
        shim.draw()
    with pytest.raises(ValueError, match="link"):
        shim.draw((-2, 0))


@pytest.mark.parametrize("loss", [-0.1, 1.1, float("nan")])
def test_loss_must_be_a_probability(loss: float) -> None:
    with pytest.raises(ValueError, match="loss"):
        Shim(parse_delay("0"), loss, np.random.default_rng(0), per_link=False)


def test_delay_must_be_parsed() -> None:
    with pytest.raises(TypeError, match="parse_delay"):
        Shim("2ms", 0.0, np.random.default_rng(0), per_link=False)  # type: ignore[arg-type]
