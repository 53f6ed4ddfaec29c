"""Verify a trace: re-execute the world service or one module actor against the inputs recorded in
it and compare what it would send with what was recorded, message for message (docs/DESIGN.md §6).

Re-execution drives the very protocol objects the actors connect to Zenoh (:mod:`srmr_actors.protocol`):
the world is a ``WorldEpisode`` per episode, fed the recorded actions; a module is a ``ModuleCore``
fed its recorded observations and rewards, whose ``Agreement`` takes the neighbours' recorded
values. Outputs are built with ``codec.encode`` and compared field by field on the wire form,
except for what depends on wall clocks or on other traffic (:data:`NOT_COMPARED`). Supported:
sequential and snapshot activation for the world; sync agreement without a time budget for a
module (free activation and async agreement depend on arrival times a trace cannot replay).

Only complete episodes are compared (those whose end the world announced on ``world/ctl``): a
trace of an interrupted run holds a partial last episode, and the verdict says how many were
skipped. Within them a missing message is itself reported as the divergence.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import msgpack
import numpy as np

from srmr_actors.config import RunConfig
from srmr_actors.protocol import (
    READY_BODY,
    AgreementInbox,
    Ask,
    ModuleCore,
    WorldEpisode,
    answer_turns,
    end_body,
    play,
    start_body,
    stop_body,
    turns_body,
)
from srmr_actors.streams import world_rng
from srmr_actors.transport import keys
from srmr_actors.transport.codec import (
    HEADER_FIELDS,
    SCHEMA_VERSION,
    WORLD,
    ArrayType,
    Header,
    Message,
    Reject,
    decode,
    encode,
)
from srmr_actors.transport.messages import SCHEMAS

from .answers import Answer, hosts, recorded_answers
from .header import unpack
from .reader import Trace

__all__ = ["NOT_COMPARED", "Divergence", "Verdict", "verify"]

NOT_COMPARED: dict[str, tuple[str, ...]] = {
    "*": ("stamp",),
    "stats": ("agree_s", "rejects", "host", "acts_sent"),
}
"""Fields left out of the comparison, per key kind: the sender's wall clock (every message), the
agreement wall time, and what belongs to the module's whole process: its reject count (it depends
on traffic to the other modules of that process), its host id and its count of batched answers.
A module's own entries of its process's ACTS messages are compared, as ``<acts key>[<module>]``."""

@dataclass(frozen=True)
class Divergence:
    """The first message whose re-executed form differs from the recorded one."""

    key: str
    ep: int
    """The message's ``ep`` on the wire (from 0); printed counted from 1, as in metrics.csv."""
    t: int
    seq: int
    field: str
    """The differing field (``name[i]`` for an array element), or ``<message>`` when one is missing."""
    recorded: str
    replayed: str

    def __str__(self) -> str:
        return (f"first divergence on {self.key} (episode {self.ep + 1}, t {self.t}, seq {self.seq}): "
                f"field {self.field}: recorded {self.recorded}, replayed {self.replayed}")


@dataclass(frozen=True)
class Verdict:
    """The outcome of :func:`verify`."""

    actor: str
    compared: int
    """Messages compared before the divergence (all of them when identical)."""
    divergence: Divergence | None
    notes: tuple[str, ...] = field(default=())

    @property
    def identical(self) -> bool:
        return self.divergence is None

    def __str__(self) -> str:
        head = (f"{self.actor}: identical ({self.compared} messages compared)" if self.identical
                else f"{self.actor}: {self.divergence} (after {self.compared} identical messages)")
        return "\n".join([head, *(f"  note: {n}" for n in self.notes)])


class _Rec(NamedTuple):
    """One recorded message, parsed once."""

    key: str
    kind: str
    mid: int | None
    doc: dict[str, Any] | None
    """The raw msgpack map (None when the payload is not a map)."""
    msg: Message | None
    """Schema-checked, as a receiver would see it (None when a receiver would reject it)."""


def _entry_key(run: str, host: int, mid: int) -> str:
    """What verify calls module mid's entries of the ACTS messages of host ``host``."""
    return f"{keys.acts(run, host)}[{mid}]"


def _entries(run: str, answers: list[Answer]) -> list[_Rec]:
    """Each batched answer as a message of its own, numbered per module: what a module's
    re-execution is compared with."""
    seq: dict[str, int] = {}
    out = []
    for a in answers:
        if a.host is None:
            continue
        key = _entry_key(run, a.host, a.module)
        seq[key] = seq.get(key, -1) + 1
        doc = {"v": SCHEMA_VERSION, "run": run, "ep": a.ep, "t": a.t, "src": a.module, "seq": seq[key], "stamp": 0,
               "a": a.action}
        out.append(_Rec(key, "act", a.module, doc, None))
    return out


def _triples(recs: list[_Rec]) -> list[tuple[str, int | None, Message]]:
    return [(r.kind, r.mid, r.msg) for r in recs if r.msg is not None]


def _index(trace: Trace, run: str, n: int) -> list[_Rec]:
    senders = range(WORLD, n)
    out = []
    for m in trace.messages:
        try:
            key_run, kind, mid = keys.parse(m.key)
        except ValueError:
            continue
        if key_run != run or kind == "alive":
            continue
        try:
            msg = decode(m.payload, SCHEMAS[kind], run=run, senders=senders, limits={"n_modules": n})
        except Reject:
            msg = None
        out.append(_Rec(m.key, kind, mid, unpack(m.payload), msg))
    return out


class _Outbox:
    """What the re-executed actor sends: encoded like the real Outbox, seq counted per key."""

    def __init__(self, run: str) -> None:
        self.run = run
        self.sent: list[tuple[str, dict[str, Any]]] = []
        """(key, the message's msgpack map) in sending order."""
        self.seq: dict[str, int] = {}

    def put(self, key: str, src: int, body: dict[str, Any], *, ep: int, t: int) -> None:
        seq = self.seq.get(key, 0)
        self.seq[key] = seq + 1
        self.sent.append((key, msgpack.unpackb(encode(Header(self.run, ep, t, src, seq, 0), body), raw=False)))


# -- the world --------------------------------------------------------------------------------------

def complete_episodes(recs: list[_Rec], cfg: RunConfig) -> int:
    """How many episodes from the first the trace holds whole: those whose end the world announced."""
    ended = {r.msg.ep for r in recs if r.kind == "ctl" and r.msg is not None and r.msg.src == WORLD
             and r.msg.body["cmd"] == "end"}
    done = 0
    while done < cfg.episodes and done in ended:
        done += 1
    return done


def _world(recs: list[_Rec], cfg: RunConfig, run: str, episodes: int) -> _Outbox:
    """The world's messages, re-executed by the protocol's WorldEpisode from the recorded actions."""
    acts: dict[tuple[int, int, int], int] = {}
    for a in recorded_answers(_triples(recs)):
        acts.setdefault((a.module, a.ep, a.t), a.action)
    n = cfg.n_modules
    out = _Outbox(run)
    rng = world_rng(cfg.seed)
    ctl = keys.world_ctl(run)
    for ep in range(episodes):
        out.put(ctl, WORLD, start_body(n, cfg.rounds), ep=ep, t=0)
        episode = WorldEpisode(cfg, ep, rng, alive=range(n))

        def send(asks: list[Ask], ep: int = ep) -> None:
            body = turns_body(asks)
            if body is not None:
                out.put(keys.world_turns(run), WORLD, body, ep=ep, t=asks[0].t)
                return
            for ask in asks:
                out.put(keys.obs(run, ask.module), WORLD, ask.body, ep=ep, t=ask.t)

        play(episode, lambda ask, ep=ep: acts.get((ask.module, ep, ask.t)), send)
        rewards, reward = episode.rewards()
        for rw in rewards:
            out.put(keys.reward(run, rw.module), WORLD, rw.body, ep=ep, t=cfg.steps)
        out.put(ctl, WORLD, end_body(reward), ep=ep, t=cfg.steps)
    if episodes == cfg.episodes:
        out.put(ctl, WORLD, stop_body("finished"), ep=episodes, t=0)
    return out


# -- one module ------------------------------------------------------------------------------------

def _module(recs: list[_Rec], cfg: RunConfig, run: str, mid: int, episodes: int) -> _Outbox:
    """Module mid's messages, re-executed by the protocol's ModuleCore from its recorded inputs."""
    if cfg.learner == "centralized":
        raise ValueError("a centralized run has no module actors to verify; use --actor world")
    if cfg.learner != "local" and cfg.mode != "sync":
        raise ValueError("verify re-executes sync agreement; async rounds use whatever values had arrived "
                         "at each moment, which a trace does not hold")
    if cfg.learner != "local" and cfg.agree_time:
        raise ValueError(f"agree time budget {cfg.agree_time}s: rounds cut by a wall clock cannot be re-executed")
    core = ModuleCore(mid, cfg)
    inbox = AgreementInbox(cfg)
    for r in recs:
        if r.kind == "agree" and r.msg is not None and r.msg.src == r.mid:
            with contextlib.suppress(Reject):
                inbox.add(r.msg.ep, r.msg.src, r.msg.t, r.msg.body)
    out = _Outbox(run)
    k_act, k_agree, k_stats = keys.act(run, mid), keys.agree(run, mid), keys.stats(run, mid)
    k_entry = _entry_key(run, hosts(_triples(recs)).get(mid, mid), mid)
    out.put(k_stats, mid, READY_BODY, ep=0, t=0)
    for r in recs:
        m = r.msg
        if (r.mid != mid and r.kind != "turns") or m is None or m.src != WORLD or not core.episode <= m.ep < episodes:
            continue
        try:
            if r.kind == "turns":
                body, _ = answer_turns({mid: core}, m.ep, m.t, m.body)
                if body is not None:
                    out.put(k_entry, mid, {"a": int(body["actions"][0])}, ep=m.ep, t=m.t)
            elif r.kind == "obs":
                out.put(k_act, mid, core.act(m.ep, m.t, m.body), ep=m.ep, t=m.t)
            elif r.kind == "reward":
                agreement = core.agreement(m.ep, m.body)
                while agreement is not None and not agreement.done():
                    out.put(k_agree, mid, agreement.outgoing(), ep=m.ep, t=agreement.wire_round)
                    agreement.take_round(inbox)
                r_used = core.update(m.ep, m.body, agreement)
                mixing = core.theta_mixing(m.ep, m.body)
                while mixing is not None and not mixing.done():
                    out.put(k_agree, mid, mixing.outgoing(), ep=m.ep, t=mixing.wire_round)
                    mixing.take_round(inbox)
                if mixing is not None:
                    core.mix(mixing)
                n_agree = out.seq.get(k_agree, 0)
                sent = out.seq.get(k_act, 0) + n_agree + out.seq[k_stats] + 1
                out.put(k_stats, mid, core.report(r_used, rejects=0, agree_s=0.0, sent=sent, agree_sent=n_agree),
                        ep=m.ep, t=0)
        except Reject:
            continue  # the actor rejects it too, and sends nothing
    return out


# -- comparison ------------------------------------------------------------------------------------

def _show(value: Any) -> str:
    text = repr(value.item() if isinstance(value, np.generic) else value)
    return text if len(text) <= 80 else text[:77] + "..."


def _first_difference(kind: str, sent: dict[str, Any], recorded: dict[str, Any]) -> tuple[str, str, str] | None:
    """(field, recorded, replayed) of the first differing field, header first, in the sender's order."""
    skip = set(NOT_COMPARED["*"]) | set(NOT_COMPARED.get(kind, ()))
    schema = SCHEMAS[kind]  # type: ignore[index]
    names = [*HEADER_FIELDS, *(k for k in sent if k not in HEADER_FIELDS),
             *(k for k in recorded if k not in sent and k not in HEADER_FIELDS)]
    for name in names:
        if name in skip:
            continue
        if name not in recorded or name not in sent:
            return name, ("absent" if name not in recorded else _show(recorded[name])), \
                ("absent" if name not in sent else _show(sent[name]))
        a, b = recorded[name], sent[name]
        spec = schema.fields.get(name)
        if spec is not None and isinstance(spec.type, ArrayType) and isinstance(a, bytes) and isinstance(b, bytes):
            xa, xb = np.frombuffer(a, spec.type.dtype), np.frombuffer(b, spec.type.dtype)
            if len(xa) != len(xb):
                return f"{name} (length)", str(len(xa)), str(len(xb))
            bad = np.nonzero(xa != xb)[0]
            if len(bad):
                j = int(bad[0])
                return f"{name}[{j}]", _show(xa[j]), _show(xb[j])
        elif type(a) is not type(b) or a != b:
            return name, _show(a), _show(b)
    return None


def _compare(recs: list[_Rec], out: _Outbox, src: int, actor: str, episodes: int, notes: list[str]) -> Verdict:
    """Each message the re-execution sent against the recorded one of the same key and seq; recorded
    messages of episodes from ``episodes`` on (incomplete ones) are not compared, unless re-sent."""
    mine = set(out.seq)
    sent_seqs = {(key, doc["seq"]) for key, doc in out.sent}
    recorded: dict[tuple[str, int], tuple[int, str, dict[str, Any]]] = {}
    foreign = 0
    for where, r in enumerate(recs):
        if r.key not in mine:
            continue
        if r.doc is None or r.doc.get("src") != src or not isinstance(r.doc.get("seq"), int):
            foreign += 1
            continue
        later = not isinstance(r.doc.get("ep"), int) or r.doc["ep"] >= episodes
        if later and (r.key, r.doc["seq"]) not in sent_seqs:
            continue
        recorded.setdefault((r.key, r.doc["seq"]), (where, r.kind, r.doc))
    if foreign:
        notes.append(f"{foreign} recorded messages on {actor}'s keys are not {actor}'s (foreign or corrupt); ignored")
    for count, (key, sent) in enumerate(out.sent):
        rec = recorded.pop((key, sent["seq"]), None)
        if rec is None:
            return Verdict(actor, count, Divergence(key, sent["ep"], sent["t"], sent["seq"], "<message>",
                                                    "absent (a gap, or the trace ends)", "sent"), tuple(notes))
        diff = _first_difference(rec[1], sent, rec[2])
        if diff is not None:
            return Verdict(actor, count, Divergence(key, sent["ep"], sent["t"], sent["seq"], *diff), tuple(notes))
    if recorded:
        key, seq = min(recorded, key=lambda ks: recorded[ks][0])
        doc = recorded[(key, seq)][2]
        return Verdict(actor, len(out.sent), Divergence(key, doc.get("ep", -1), doc.get("t", -1), seq, "<message>",
                                                        "recorded", "not sent by the re-execution"), tuple(notes))
    return Verdict(actor, len(out.sent), None, tuple(notes))


def verify(trace: Trace, actor: str = "world") -> Verdict:
    """Re-execute ``actor`` (``"world"`` or ``"m/<id>"``) from ``trace``'s inputs and compare its outputs.

    Raises ValueError for an unknown actor, a trace without config metadata or with several runs,
    and for configurations whose re-execution would depend on timing (see the module docstring).
    """
    cfg = trace.config
    run = trace.run_id("verify")
    n = cfg.n_modules
    head, _, tail = actor.partition("/")
    if actor != "world" and (head != "m" or not tail.isdigit() or not 0 <= int(tail) < n):
        raise ValueError(f"actor {actor!r} is invalid; use world or m/ID with ID in 0..{n - 1}")
    if actor == "world" and cfg.activation == "free":
        raise ValueError("verify re-executes sequential and snapshot activation; free activation applies "
                         "answers in their wall-clock arrival order at the world, which a trace does not hold")
    recs = _index(trace, run, n)
    notes: list[str] = [] if trace.complete else [trace.problem]
    episodes = complete_episodes(recs, cfg)
    started = {r.msg.ep for r in recs if r.kind == "ctl" and r.msg is not None and r.msg.src == WORLD
               and r.msg.body["cmd"] == "start"}
    skipped = len({ep for ep in started if ep >= episodes})
    if episodes < cfg.episodes:
        notes.append(f"compared the {episodes} complete episodes of {cfg.episodes}; skipped {skipped} incomplete "
                     f"episode{'s' if skipped != 1 else ''} (no end recorded), and the stop message")
    if actor == "world":
        return _compare(recs, _world(recs, cfg, run, episodes), WORLD, actor, episodes, notes)
    mid = int(tail)
    entries = _entries(run, recorded_answers(_triples(recs)))
    return _compare(recs + entries, _module(recs, cfg, run, mid, episodes), mid, actor, episodes, notes)
