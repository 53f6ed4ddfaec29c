"""Codec and message schemas: round trips, every reject kind, and fuzzing that finds only Rejects."""

import logging
import math
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from srmr_actors.transport.codec import (
    F64_ARRAY,
    HEADER_FIELDS,
    I32_ARRAY,
    REJECT_KINDS,
    SCHEMA_VERSION,
    WORLD,
    Field,
    Header,
    Message,
    Reject,
    RejectCounter,
    Schema,
    array_range,
    decode,
    encode,
)
from srmr_actors.transport.keys import MODULE_KINDS
from srmr_actors.transport.messages import ACT, ACTS, AGREE, CTL, OBS, REWARD, SCHEMAS, STATS, TURNS

RUN = "run-1"
LIMITS = {"n_modules": 15}
HEADER = Header(run=RUN, ep=4, t=7, src=2, seq=11, stamp=1_700_000_000_000_000_000)

VALID_BODIES: dict[str, tuple[Schema, dict[str, Any]]] = {
    "ctl": (CTL, {"cmd": "end", "reward": 1.25, "n": 15, "reason": "episode over"}),
    "ctl-minimal": (CTL, {"cmd": "start"}),
    "ctl-start": (CTL, {"cmd": "start", "n": 15, "rounds": 10}),
    "obs": (OBS, {"obs": 511, "mask": 0b100000001, "turn": 3}),
    "act": (ACT, {"a": 8}),
    "turns": (TURNS, {"mods": np.array([14, 2], np.int32), "views": np.array([511, 0], np.int32),
                      "masks": np.array([0b100000001, 1], np.int32), "turns": np.array([0, 1], np.int32)}),
    "acts": (ACTS, {"mods": np.array([2, 3], np.int32), "actions": np.array([8, 0], np.int32)}),
    "reward": (
        REWARD,
        {
            "r": -0.5,
            "nbrs": np.array([1, 3], np.int32),
            "degs": np.array([2, 4], np.int32),
            "n": 15,
            "pos": np.array([4, 0], np.int32),
            "npos": np.array([3, 0, 4, 1], np.int32),
        },
    ),
    "agree": (
        AGREE,
        {
            "deg": 3,
            "r": 0.25,
            "w": 0.5,
            "idx": np.array([0, 17, 4607], np.int32),
            "n_val": np.array([1.0, 2.0, 0.5]),
            "e_val": np.array([0.1, 0.2, 0.3]),
            "size": 4608,
        },
    ),
    "agree-empty": (
        AGREE,
        {
            "deg": 0,
            "r": 0.0,
            "w": 1.0,
            "idx": np.array([], np.int32),
            "n_val": np.array([]),
            "e_val": np.array([]),
            "size": 0,
        },
    ),
    "stats": (STATS, {"r_used": 0.75, "rejects": 0, "disagreement": 1e-9}),
}


def _decode(payload: bytes, schema: Schema = ACT, **kwargs: Any) -> Message:
    options: dict[str, Any] = {"run": RUN, "senders": range(15), "limits": LIMITS, **kwargs}
    return decode(payload, schema, **options)


def _raw(**fields: Any) -> bytes:
    """A payload with a valid header for ACT, with fields overridden (None removes one)."""
    doc: dict[Any, Any] = {
        "v": SCHEMA_VERSION,
        "run": RUN,
        "ep": 4,
        "t": 7,
        "src": 2,
        "seq": 0,
        "stamp": 5,
        "a": 3,
    }
    doc.update(fields)
    return bytes(msgpack.packb({k: v for k, v in doc.items() if v is not None}, use_bin_type=True))


def _reject_kind(payload: bytes, schema: Schema = ACT, **kwargs: Any) -> str:
    with pytest.raises(Reject) as info:
        _decode(payload, schema, **kwargs)
    return info.value.kind


@pytest.mark.parametrize("name", VALID_BODIES)
def test_round_trip_keeps_header_and_body(name: str) -> None:
    schema, body = VALID_BODIES[name]
    msg = _decode(encode(HEADER, body), schema)
    assert msg.header == HEADER
    assert msg.body.keys() == body.keys()
    for field, value in body.items():
        if isinstance(value, np.ndarray):
            assert msg.body[field].dtype == value.dtype.newbyteorder("<")
            np.testing.assert_array_equal(msg.body[field], value)
        else:
            assert msg.body[field] == value and type(msg.body[field]) is type(value)


def test_arrays_travel_as_little_endian_bin() -> None:
    big_endian = np.array([1.5, -2.0], dtype=">f8")
    doc = msgpack.unpackb(encode(HEADER, {"x": big_endian}), raw=False)
    assert doc["x"] == np.array([1.5, -2.0], "<f8").tobytes()


def test_decoded_arrays_are_read_only() -> None:
    msg = _decode(encode(HEADER, VALID_BODIES["agree"][1]), AGREE)
    assert not msg.body["n_val"].flags.writeable


def test_numpy_scalars_encode_as_python_numbers() -> None:
    msg = _decode(encode(HEADER, {"a": np.int64(4)}))
    assert msg.body == {"a": 4} and type(msg.body["a"]) is int
    msg = _decode(encode(HEADER, {"r_used": np.float64(0.5), "rejects": np.int32(2)}), STATS)
    assert msg.body == {"r_used": 0.5, "rejects": 2}


def test_world_is_a_valid_sender() -> None:
    header = Header(run=RUN, ep=0, t=0, src=WORLD, seq=0, stamp=0)
    assert _decode(encode(header, {"obs": 0, "mask": 1, "turn": 0}), OBS, senders={WORLD}).src == WORLD


# --- every reject kind ---------------------------------------------------------------------------


def test_oversized() -> None:
    assert _reject_kind(_raw(), max_bytes=10) == "oversized"


@pytest.mark.parametrize("payload", [b"", b"\xc1", b"\x92\x01", _raw() + b"\x00", b"\x81\x92\x01\x02\x03"])
def test_msgpack(payload: bytes) -> None:
    assert _reject_kind(payload) == "msgpack"


@pytest.mark.parametrize(
    "payload",
    [
        msgpack.packb([1, 2, 3]),
        _raw(a=None),  # missing
        _raw(b=1),  # unknown
        _raw(a=3.0),  # float is not int
        _raw(a=True),  # bool is not int
        _raw(run=7),
        _raw(src="2"),
        _raw(seq=False),
        _raw(stamp=None),
        msgpack.packb({**msgpack.unpackb(_raw()), b"a": 1}),  # bin key
    ],
)
def test_schema(payload: bytes) -> None:
    assert _reject_kind(payload) == "schema"


def test_schema_of_arrays() -> None:
    body = dict(VALID_BODIES["reward"][1])
    assert _reject_kind(encode(HEADER, dict(body, degs=np.array([2], np.int32))), REWARD) == "schema"
    doc = msgpack.unpackb(encode(HEADER, body))
    assert _reject_kind(msgpack.packb({**doc, "nbrs": [1, 3]}), REWARD) == "schema"
    assert _reject_kind(msgpack.packb({**doc, "nbrs": b"\x01\x00\x00"}), REWARD) == "schema"


@pytest.mark.parametrize("v", [None, 0, 2, "1", True, 1.0])
def test_version(v: object) -> None:
    assert _reject_kind(_raw(v=v)) == "version"


def test_run() -> None:
    assert _reject_kind(_raw(run="run-2")) == "run"


def test_sender() -> None:
    assert _decode(_raw(src=3), senders={3}).src == 3
    assert _reject_kind(_raw(src=3), senders={0, 1, 2}) == "sender"
    assert _reject_kind(_raw(src=3, a=99), senders={0, 1}) == "sender"  # checked before the body
    assert _reject_kind(_raw(src=-1)) == "sender"  # the world is not in range(15)


def test_episode() -> None:
    assert _decode(_raw(ep=4), min_ep=4).ep == 4
    assert _reject_kind(_raw(ep=3), min_ep=4) == "episode"
    assert _reject_kind(_raw(ep=-1)) == "episode"


@pytest.mark.parametrize(
    ("schema", "body"),
    [
        (ACT, {"a": 9}),
        (ACT, {"a": -1}),
        (OBS, {"obs": 512, "mask": 1, "turn": 0}),
        (OBS, {"obs": 0, "mask": 512, "turn": 0}),
        (OBS, {"obs": 0, "mask": 1, "turn": -1}),
        (CTL, {"cmd": "pause"}),
        (CTL, {"cmd": "stop", "reason": "x" * 201}),
        (CTL, {"cmd": "start", "n": 0}),
        (CTL, {"cmd": "start", "n": 15, "rounds": -1}),
        (CTL, {"cmd": "end", "reward": math.nan}),
        (REWARD, dict(VALID_BODIES["reward"][1], r=math.inf)),
        (REWARD, dict(VALID_BODIES["reward"][1], nbrs=np.array([1, 15], np.int32))),
        (REWARD, dict(VALID_BODIES["reward"][1], degs=np.array([-1, 2], np.int32))),
        (AGREE, dict(VALID_BODIES["agree"][1], idx=np.array([0, 17, 4608], np.int32))),
        (AGREE, dict(VALID_BODIES["agree"][1], e_val=np.array([0.1, np.nan, 0.3]))),
        (AGREE, dict(VALID_BODIES["agree"][1], size=-1)),
        (AGREE, dict(VALID_BODIES["agree"][1], deg=15)),
        (TURNS, dict(VALID_BODIES["turns"][1], mods=np.array([14, 15], np.int32))),
        (TURNS, dict(VALID_BODIES["turns"][1], views=np.array([512, 0], np.int32))),
        (ACTS, dict(VALID_BODIES["acts"][1], actions=np.array([9, 0], np.int32))),
        (STATS, {"r_used": 0.0, "rejects": 0, "host": -1}),
        (STATS, {"r_used": 0.0, "rejects": -2}),
        (STATS, {"r_used": 0.0, "rejects": 0, "extra": math.inf}),
    ],
)
def test_range(schema: Schema, body: dict[str, Any]) -> None:
    assert _reject_kind(encode(HEADER, body), schema) == "range"


@pytest.mark.parametrize("name", ["t", "seq", "stamp"])
def test_range_of_header(name: str) -> None:
    assert _reject_kind(_raw(**{name: -1})) == "range"


def test_extra_fields_must_match_the_extra_type() -> None:
    assert _reject_kind(encode(HEADER, {"r_used": 0.0, "rejects": 0, "note": "hi"}), STATS) == "schema"


def test_a_missing_limit_is_a_receiver_bug_not_a_reject() -> None:
    payload = encode(HEADER, VALID_BODIES["reward"][1])
    with pytest.raises(ValueError, match="n_modules") as info:
        decode(payload, REWARD, run=RUN, senders=range(15))
    assert not isinstance(info.value, Reject)


def test_reject_kinds_are_closed_and_pickle() -> None:
    import pickle

    with pytest.raises(ValueError, match="unknown"):
        Reject("bogus", "x")  # type: ignore[arg-type]
    copy = pickle.loads(pickle.dumps(Reject("range", "a=9")))
    assert (copy.kind, copy.detail, str(copy)) == ("range", "a=9", "range: a=9")


# --- sender-side errors --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "fields",
    [{"run": "a/b"}, {"ep": -1}, {"t": True}, {"src": -2}, {"seq": 1.0}, {"stamp": -5}],
)
def test_header_refuses_bad_values(fields: dict[str, Any]) -> None:
    values = {"run": RUN, "ep": 0, "t": 0, "src": 0, "seq": 0, "stamp": 0, **fields}
    with pytest.raises(ValueError):
        Header(**values)


@pytest.mark.parametrize("name", HEADER_FIELDS)
def test_body_cannot_shadow_the_header(name: str) -> None:
    with pytest.raises(ValueError, match="header"):
        encode(HEADER, {name: 1})


@pytest.mark.parametrize(
    "value",
    [None, [1, 2], {"a": 1}, b"raw", np.zeros(3, np.int64), np.zeros((2, 2)), np.zeros(2, np.float32)],
)
def test_encode_refuses_untyped_values(value: object) -> None:
    with pytest.raises(TypeError, match="'x'"):
        encode(HEADER, {"x": value})


def test_schema_definitions_are_checked() -> None:
    with pytest.raises(ValueError, match="clashes"):
        Schema({"seq": Field(int)})
    with pytest.raises(ValueError, match="not an array field"):
        Schema({"a": Field(int)}, same_length=(("a",),))
    with pytest.raises(ValueError, match="required int"):
        Schema({"n": Field(int, optional=True), "idx": Field(I32_ARRAY, hi="n")})
    with pytest.raises(TypeError, match="unsupported"):
        Field(bytes)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_len or choices"):
        Field(str, hi=3)
    with pytest.raises(ValueError, match="choices"):
        Field(F64_ARRAY, choices=frozenset({1}))


def test_every_key_kind_has_a_schema() -> None:
    assert set(SCHEMAS) == {"ctl", "turns", *MODULE_KINDS} == {"ctl", "obs", "act", "turns", "acts", "reward",
                                                                "agree", "stats"}


# --- counting ------------------------------------------------------------------------------------


def test_reject_counter_counts_every_kind_and_logs_each_once(caplog: pytest.LogCaptureFixture) -> None:
    counter = RejectCounter()
    with caplog.at_level(logging.WARNING):
        for payload in [b"\xc1", b"\xc1", _raw(run="x"), b"\xc1"]:
            try:
                _decode(payload)
            except Reject as reject:
                counter.add(reject, key="srmr/run-1/m/2/act")
    assert counter.as_dict() == dict.fromkeys(REJECT_KINDS, 0) | {"msgpack": 3, "run": 1}
    assert counter.total == 4
    assert len(caplog.records) == 2
    assert "srmr/run-1/m/2/act" in caplog.records[0].getMessage()


# --- fuzzing -------------------------------------------------------------------------------------

_VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**63), 2**64 - 1),
    st.floats(),
    st.text(max_size=8),
    st.binary(max_size=24),
    st.lists(st.integers(-(2**63), 2**63 - 1), max_size=3),
)
_NAMES = st.one_of(st.sampled_from([*HEADER_FIELDS, *AGREE.fields, *REWARD.fields, "a"]), st.text(max_size=4))


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=256), st.sampled_from(sorted(SCHEMAS)))
def test_random_bytes_only_ever_raise_reject(payload: bytes, kind: str) -> None:
    try:
        _decode(payload, SCHEMAS[kind])  # type: ignore[index]
    except Reject:
        pass


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(_NAMES, _VALUES, max_size=10), st.sampled_from(sorted(SCHEMAS)))
def test_random_maps_only_ever_raise_reject(doc: dict[str, Any], kind: str) -> None:
    payload = msgpack.packb({"v": 1, "run": RUN, "ep": 0, "t": 0, "src": 0, "seq": 0, "stamp": 0, **doc})
    try:
        msg = _decode(payload, SCHEMAS[kind])  # type: ignore[index]
    except Reject:
        return
    assert msg.run == RUN


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(sorted(VALID_BODIES)), st.data())
def test_corrupted_valid_payloads_only_ever_raise_reject(name: str, data: st.DataObject) -> None:
    schema, body = VALID_BODIES[name]
    payload = bytearray(encode(HEADER, body))
    for _ in range(data.draw(st.integers(1, 4))):
        payload[data.draw(st.integers(0, len(payload) - 1))] = data.draw(st.integers(0, 255))
    try:
        _decode(bytes(payload), schema)
    except Reject:
        pass


def test_theta_rounds_carry_theta_of_either_sign_within_what_gaps_can_move_it() -> None:
    """Rounds from K on mix theta: negative entries pass, a poisoned 1e300 or a reward does not."""
    from srmr_actors.config import RunConfig
    from srmr_actors.transport.options import ActorOptions

    cfg = RunConfig(shape="3x2", episodes=10, steps=5, learner="agree-all", rounds=2, theta_rounds=1)
    bounds = ActorOptions().wire_bounds(cfg)

    def body(n_val, r=0.0) -> dict:
        return {"deg": 2, "r": r, "w": 1.0, "idx": np.arange(len(n_val), dtype=np.int32),
                "n_val": np.array(n_val, dtype=np.float64), "e_val": np.zeros(len(n_val)), "size": 2304}

    bounds.agree(body([-0.25, 0.4]), cfg.rounds)  # theta: either sign
    with pytest.raises(Reject, match="outside"):
        bounds.agree(body([-0.25, 0.4]), cfg.rounds - 1)  # the same values as counts: refused
    with pytest.raises(Reject, match="outside"):
        bounds.agree(body([1e300]), cfg.rounds)
    with pytest.raises(Reject, match="outside"):
        bounds.agree(body([0.1], r=3.0), cfg.rounds)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=40),
       st.lists(st.integers(-(2**31), 2**31 - 1), min_size=1, max_size=40))
def test_array_range_is_min_max_and_finiteness_in_one_pass(floats: list[float], ints: list[int]) -> None:
    f8, i4 = np.array(floats), np.array(ints, np.int32)
    least, most, finite = array_range(f8)
    assert finite == bool(np.isfinite(f8).all())
    if finite:
        assert (least, most) == (f8.min(), f8.max())
    assert array_range(i4) == (i4.min(), i4.max(), True)
