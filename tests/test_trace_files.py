"""Trace files without a network: gap counting, MCAP writing and reading, damaged files, key filters."""

from __future__ import annotations

import base64
import json
import time
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from srmr_actors.config import RunConfig
from srmr_actors.trace import DecoderFactory
from srmr_actors.trace.decoder import decode_message
from srmr_actors.trace.export import export_json
from srmr_actors.trace.gaps import SeqTracker
from srmr_actors.trace.info import trace_info
from srmr_actors.trace.keyexpr import key_filter, matches
from srmr_actors.trace.reader import read_trace, recording_summary
from srmr_actors.trace.replay import retarget
from srmr_actors.trace.schemas import ARRAY_FIELDS, channel_schema, json_schema
from srmr_actors.trace.writer import CONFIG_METADATA, TraceWriter
from srmr_actors.transport import keys
from srmr_actors.transport.codec import WORLD, Header, decode, encode
from srmr_actors.transport.messages import AGREE, OBS

RUN = "files"


def test_gaps_are_the_seqs_never_seen_up_to_the_highest():
    g = SeqTracker()
    for seq in (0, 1, 3, 2, 2, 6):
        g.add("k", 0, seq)
    g.add("k", 1, 0)
    s = g.streams[("k", 0)]
    assert (s.received, s.duplicates, s.reordered, s.missing, s.top) == (6, 1, 1, 2, 6)
    assert g.missing == 2 and g.streams[("k", 1)].missing == 0
    with pytest.raises(ValueError, match="seq -1"):
        g.add("k", 0, -1)


def _write(path, n: int = 3000):
    """n observations of 3 modules and an agreement table per 100: enough for several chunks."""
    cfg = RunConfig(shape="3x1")
    with TraceWriter(path, {"config": cfg.to_json(), "options": "{}"}) as w:
        for i in range(n):
            mid = i % 3
            t0 = time.time_ns()
            w.add(keys.obs(RUN, mid), encode(Header(RUN, 0, i // 3, WORLD, i // 3, t0),
                                             {"obs": 5, "mask": 3, "turn": mid}), t0 + 1000)
            if i % 100 == 0:
                body = {"deg": 1, "r": 0.5, "w": 1.0, "idx": np.arange(200, dtype=np.int32),
                        "n_val": np.random.default_rng(i).random(200), "e_val": np.ones(200), "size": 2304}
                w.add(keys.agree(RUN, 0), encode(Header(RUN, 0, i // 100, 0, i // 100, t0), body), t0 + 2000)
        w.add(keys.obs(RUN, 0), b"\xc1 not msgpack", time.time_ns())
    return cfg


def test_written_trace_opens_with_the_mcap_reader_and_keeps_order_times_and_metadata(tmp_path):
    path = tmp_path / "a.mcap"
    cfg = _write(path)
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == {keys.obs(RUN, i) for i in range(3)} | {keys.agree(RUN, 0)}
        assert {c.message_encoding for c in channels.values()} == {"msgpack"}
        assert {summary.schemas[c.schema_id].name for c in channels.values()} == {"srmr.obs", "srmr.agree"}
        assert summary.statistics.message_count == 3000 + 30 + 1
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert RunConfig.from_dict(json.loads(meta[CONFIG_METADATA]["config"])) == cfg
    trace = read_trace(path)
    assert trace.complete and not trace.problem and trace.config == cfg
    assert len(trace.messages) == 3031
    decoded = [decode(m.payload, OBS, run=RUN, senders={WORLD}) for m in trace.messages if m.key.endswith("obs")
               and m.payload[:1] != b"\xc1"]
    assert [d.t for d in decoded if d.body["turn"] == 1] == list(range(1000))
    assert all(m.log_ns - m.publish_ns in (1000, 2000) for m in trace.messages[:-1])
    rec = recording_summary(path)
    assert rec["messages"] == 3031 and rec["missing"] == 0 and rec["undecodable"] == 1
    info = trace_info(trace)
    assert info["missing"] == 0 and info["keys"][keys.agree(RUN, 0)]["messages"] == 30


def test_truncated_trace_is_read_up_to_its_last_complete_chunk(tmp_path):
    path = tmp_path / "a.mcap"
    _write(path)
    data = path.read_bytes()
    whole = read_trace(path).messages
    for cut in (len(data) // 2, len(data) - 10):
        short = tmp_path / f"cut{cut}.mcap"
        short.write_bytes(data[:cut])
        trace = read_trace(short)
        assert not trace.complete and ("truncated" in trace.problem or "footer" in trace.problem)
        assert 0 < len(trace.messages) <= len(whole)
        assert trace.messages == whole[:len(trace.messages)]  # a prefix, in order, nothing invented
        assert trace.config == read_trace(path).config
        assert recording_summary(short) == trace.recording


def test_damaged_chunk_stops_reading_with_the_offset_and_a_non_trace_is_refused(tmp_path):
    path = tmp_path / "a.mcap"
    _write(path)
    with path.open("rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    middle = chunks[len(chunks) // 2]
    data = bytearray(path.read_bytes())
    data[middle.chunk_start_offset + middle.chunk_length // 2] ^= 0xFF  # inside a compressed chunk
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    trace = read_trace(bad)
    assert not trace.complete and "damaged near byte" in trace.problem
    assert trace.messages == read_trace(path).messages[:len(trace.messages)]
    for name, content in (("text.mcap", b"just some text, not a trace"), ("empty.mcap", b"")):
        (tmp_path / name).write_bytes(content)
        with pytest.raises(ValueError, match="is not an MCAP trace"):
            read_trace(tmp_path / name)
    with pytest.raises(FileNotFoundError):
        read_trace(tmp_path / "missing.mcap")


def test_key_patterns_follow_zenoh_wildcards():
    key = keys.act("r1", 3)
    assert matches("m/*/act", key) and matches("m/3/**", key) and matches("**", key)
    assert matches("srmr/*/m/3/act", key) and not matches("m/3", key) and not matches("world/ctl", key)
    keep = key_filter("world/ctl, m/2/**")
    assert keep(keys.world_ctl("r")) and keep(keys.obs("r", 2)) and not keep(key)
    with pytest.raises(ValueError, match="'\\*' \\(one chunk\\)"):
        key_filter("m/a*")


def test_retarget_moves_key_and_header_to_the_new_run_and_keeps_the_rest():
    body = {"deg": 1, "r": 0.5, "w": 1.0, "idx": np.array([1, 7], np.int32), "n_val": np.array([2.0, 1.0]),
            "e_val": np.array([0.5, 0.25]), "size": 8}
    payload = encode(Header("old", 3, 2, 1, 9, 12345), body)
    key, moved = retarget(keys.agree("old", 1), payload, "new")
    assert key == keys.agree("new", 1)
    m = decode(moved, AGREE, run="new", senders={1}, limits={"n_modules": 4})
    assert (m.ep, m.t, m.seq, m.stamp) == (3, 2, 9, 12345) and list(m.body["idx"]) == [1, 7]
    assert moved == encode(Header("new", 3, 2, 1, 9, 12345), body)
    with pytest.raises(ValueError, match="run id"):
        retarget(key, payload, "bad/run")


OLD_TRACE = Path(__file__).parent / "data" / "old-format-trace.mcap"
"""Written by the recorder of before channels named a schema (every channel's schema id 0)."""


def _decoded(path) -> list[tuple[str, str | None, dict]]:
    with open(path, "rb") as f:
        return [(channel.topic, schema.name if schema else None, doc) for schema, channel, _, doc
                in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]


def test_every_kind_has_a_json_schema_that_accepts_an_encoded_message_and_refuses_a_wrong_one():
    assert set(ARRAY_FIELDS) == {"nbrs", "degs", "pos", "npos", "idx", "n_val", "e_val", "mods", "views", "masks",
                                 "turns", "actions"}
    doc = decode_message(encode(Header(RUN, 0, 1, WORLD, 0, 5), {"obs": 511, "mask": 3, "turn": 0}))
    jsonschema.validate(doc, json_schema("obs"))
    for bad in ({**doc, "obs": 512}, {**doc, "extra": 1}, {k: v for k, v in doc.items() if k != "seq"}):
        with pytest.raises(jsonschema.ValidationError):
            jsonschema.validate(bad, json_schema("obs"))
    two = np.array([0, 1], np.int32)
    turns = decode_message(encode(Header(RUN, 0, 1, WORLD, 0, 5), {"mods": two, "views": two, "masks": two,
                                                                    "turns": two}))
    jsonschema.validate(turns, json_schema("turns"))
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({**turns, "views": [0, 512]}, json_schema("turns"))
    stats = decode_message(encode(Header(RUN, 0, 0, 3, 0, 5), {"r_used": 0.5, "rejects": 0, "loss": 1.5}))
    jsonschema.validate(stats, json_schema("stats"))  # stats carries extra floats by design
    assert channel_schema(f"srmr/{RUN}/alive/world") is None and channel_schema("srmr/x/elsewhere") is None


def test_written_channels_name_their_schema_and_the_standard_reader_decodes_them(tmp_path):
    path = tmp_path / "a.mcap"
    _write(path, n=300)
    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    names = {summary.schemas[c.schema_id].name for c in summary.channels.values()}
    assert names == {"srmr.obs", "srmr.agree"}
    assert all(s.encoding == "jsonschema" for s in summary.schemas.values())
    with pytest.raises(ValueError, match="not a msgpack message"):  # the corrupt payload _write adds last
        _decoded(path)
    with path.open("rb") as f:
        docs = []
        for schema, channel, message, doc in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            docs.append(doc)
            if len(docs) == 300 + 3:
                break
    agree = [d for d in docs if "idx" in d]
    assert len(agree) == 3 and agree[0]["idx"] == list(range(200)) and len(agree[0]["n_val"]) == 200
    for d in docs:
        jsonschema.validate(d, json_schema("agree" if "idx" in d else "obs"))


def test_an_old_trace_without_schemas_still_reads_decodes_and_exports(tmp_path):
    with OLD_TRACE.open("rb") as f:
        assert {c.schema_id for c in make_reader(f).get_summary().channels.values()} == {0}
    assert len(read_trace(OLD_TRACE).messages) == 14
    decoded = _decoded(OLD_TRACE)
    assert len(decoded) == 14 and {schema for _, schema, _ in decoded} == {None}
    rewards = [doc for key, _, doc in decoded if key.endswith("/reward")]
    assert rewards[1]["nbrs"] == [0] and rewards[1]["pos"] == [1, 0]
    out = tmp_path / "old.json.mcap"
    assert export_json(OLD_TRACE, out) == {"written": 14, "skipped": 0}
    _assert_json_trace_validates(out, 14)


def _assert_json_trace_validates(path, expected: int) -> None:
    """Every message of an exported trace parses as JSON and validates against its channel's schema."""
    seen = 0
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
            jsonschema.validate(json.loads(message.data), json.loads(schema.data))
            seen += 1
    assert seen == expected


def test_export_leaves_out_what_is_no_srmr_message_and_keeps_metadata_and_times(tmp_path):
    src, out = tmp_path / "a.mcap", tmp_path / "a.json.mcap"
    _write(src, n=300)
    assert export_json(src, out) == {"written": 303, "skipped": 1}
    _assert_json_trace_validates(out, 303)
    original, exported = read_trace(src), read_trace(out)
    assert exported.metadata[CONFIG_METADATA] == original.metadata[CONFIG_METADATA]
    assert [m.log_ns for m in exported.messages] == [m.log_ns for m in original.messages[:-1]]
    with pytest.raises(ValueError, match="another file"):
        export_json(src, src)


def test_trace_info_labels_its_columns_and_export_runs_from_the_command_line(tmp_path, capsys):
    from tools.cli import main

    assert main(["trace", "info", str(OLD_TRACE)]) == 0
    table = capsys.readouterr().out.splitlines()
    header = next(i for i, line in enumerate(table) if line.split()[:3] == ["key", "schema", "messages"])
    assert "first to last" in table[header]
    assert table[header + 1].split()[:3] == ["srmr/old/world/ctl", "srmr.ctl", "2"]  # the world's keys first
    out = tmp_path / "x.mcap"
    assert main(["trace", "export", str(OLD_TRACE), "--json", str(out)]) == 0
    assert f"wrote {out}: 14 JSON messages" in capsys.readouterr().out


def test_export_can_add_the_lattice_as_images_a_generic_viewer_shows(tmp_path):
    out = tmp_path / "old.json.mcap"
    assert export_json(OLD_TRACE, out, lattice=True) == {"written": 14, "skipped": 0, "lattice": 3}
    with out.open("rb") as f:
        images = [(schema, message) for schema, channel, message in make_reader(f).iter_messages()
                  if channel.topic == "/srmr/lattice"]
    assert len(images) == 3 and images[0][0].name == "foxglove.CompressedImage"
    times = [m.log_time for _, m in images]
    assert times == sorted(times)
    for schema, message in images:
        doc = json.loads(message.data)
        jsonschema.validate(doc, json.loads(schema.data))
        assert doc["format"] == "png" and base64.b64decode(doc["data"])[:8] == b"\x89PNG\r\n\x1a\n"
    assert doc["timestamp"] == {"sec": times[-1] // 10**9, "nsec": times[-1] % 10**9}
