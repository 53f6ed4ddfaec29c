"""Verify a trace: re-execute the world service or one module actor against the inputs recorded in
it and compare what it would send with what was recorded, message for message (DESIGN §6).

Re-execution uses the pure pieces the actors are made of, never their network shells: the world is
``world.Lattice`` + ``world.turn_order`` + ``streams.world_rng``, fed the recorded actions; a
module is ``learner.ModuleLearner`` / ``AgreementState``, fed its recorded observations, rewards
and neighbours' agreement values in recorded order. Outputs are built with ``codec.encode`` and
compared field by field on the wire form, except for what depends on wall clocks or on other
traffic (:data:`NOT_COMPARED`). Supported: sequential and snapshot activation for the world; sync
agreement without a time budget for a module (free activation and async agreement depend on
arrival times a trace cannot replay). Verification expects a complete trace without gaps: a missing
message is itself reported as the divergence.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, NamedTuple

import msgpack
import numpy as np

from srmr_actors.agreement import algorithm_code
from srmr_actors.config import RunConfig
from srmr_actors.learner import AgreementState, ModuleLearner
from srmr_actors.module_actor import body_to_vector, vector_to_body
from srmr_actors.streams import world_rng
from srmr_actors.transport import keys
from srmr_actors.transport.codec import (
    HEADER_FIELDS,
    WORLD,
    ArrayType,
    Header,
    Message,
    Reject,
    decode,
    encode,
)
from srmr_actors.transport.messages import SCHEMAS
from world import Lattice, turn_order
from world.actions import N_ACTIONS, bits_mask

from .header import unpack
from .reader import Trace

__all__ = ["NOT_COMPARED", "Divergence", "Verdict", "verify"]

NOT_COMPARED: dict[str, tuple[str, ...]] = {
    "*": ("stamp",),
    "stats": ("agree_s", "rejects"),
}
"""Fields left out of the comparison, per key kind: the sender's wall clock (every message), the
agreement wall time, and the reject count of the module's whole process (it depends on traffic to
the other modules of that process)."""

_ALL_LEGAL = (1 << N_ACTIONS) - 1
_BITS = 1 << np.arange(N_ACTIONS)
"""Bit a of the wire mask is action a (DESIGN §5)."""


@dataclass(frozen=True)
class Divergence:
    """The first message whose re-executed form differs from the recorded one."""

    key: str
    ep: int
    t: int
    seq: int
    field: str
    """The differing field (``name[i]`` for an array element), or ``<message>`` when one is missing."""
    recorded: str
    replayed: str

    def __str__(self) -> str:
        return (f"first divergence on {self.key} (episode {self.ep}, t {self.t}, seq {self.seq}): "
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


def _run_of(trace: Trace) -> str:
    runs = set()
    for m in trace.messages:
        try:
            runs.add(keys.parse(m.key)[0])
        except ValueError:
            continue
    if len(runs) != 1:
        raise ValueError(f"trace {trace.path} holds runs {sorted(runs)}; verify needs exactly one")
    return runs.pop()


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

def _ask(out: _Outbox, lat: Lattice, cfg: RunConfig, run: str, i: int, ep: int, t: int, turn: int) -> None:
    """The world's observation message for module i's turn (``WorldService._ask``)."""
    mask = int(lat.legal_mask(i) @ _BITS) if cfg.prescreen else _ALL_LEGAL
    out.put(keys.obs(run, i), WORLD, {"obs": lat.observe(i), "mask": mask, "turn": turn}, ep=ep, t=t)


def _world(recs: list[_Rec], cfg: RunConfig, run: str, notes: list[str]) -> _Outbox:
    if cfg.activation == "free":
        raise ValueError("verify re-executes sequential and snapshot activation; free activation applies "
                         "answers in their wall-clock arrival order at the world, which a trace does not hold")
    shape = cfg.final_shape
    n = shape.n
    acts: dict[tuple[int, int, int], int] = {}
    for r in recs:
        if r.kind == "act" and r.msg is not None and r.msg.src == r.mid:
            acts.setdefault((r.msg.src, r.msg.ep, r.msg.t), r.msg.body["a"])
    episodes = min(cfg.episodes, 1 + max((ep for _, ep, _ in acts), default=-1))
    if episodes < cfg.episodes:
        notes.append(f"the trace has actions for {episodes} of {cfg.episodes} episodes; the world's stop "
                     "message is not compared")
    out = _Outbox(run)
    rng = world_rng(cfg.seed)
    ctl = keys.world_ctl(run)
    for ep in range(episodes):
        lat = Lattice(shape.cells, shape.terrain, support=cfg.support, support_rule=cfg.support_rule)
        start = lat.positions.copy()
        out.put(ctl, WORLD, {"cmd": "start", "n": n}, ep=ep, t=0)
        for t in range(cfg.steps):
            order = [int(i) for i in turn_order(rng.random(n))]
            if cfg.activation == "sequential":
                for turn, i in enumerate(order):
                    _ask(out, lat, cfg, run, i, ep, t, turn)
                    lat.step(i, acts.get((i, ep, t), 0))
            else:  # snapshot: everyone sees the start-of-step lattice, answers applied in the drawn order
                for turn, i in enumerate(order):
                    _ask(out, lat, cfg, run, i, ep, t, turn)
                for i in order:
                    lat.step(i, acts.get((i, ep, t), 0))
        pos = lat.positions
        r = (pos[:, 0] - start[:, 0]).astype(np.float64)
        for i in range(n):
            nbrs = lat.neighbors(i)
            degs = [len(lat.neighbors(j)) for j in nbrs]
            out.put(keys.reward(run, i), WORLD, {
                "r": float(r[i]), "nbrs": np.array(nbrs, np.int32), "degs": np.array(degs, np.int32), "n": n,
                "pos": pos[i].astype(np.int32), "npos": pos[nbrs].astype(np.int32).ravel()}, ep=ep, t=cfg.steps)
        out.put(ctl, WORLD, {"cmd": "end", "reward": float(r.mean())}, ep=ep, t=cfg.steps)
    if episodes == cfg.episodes:
        out.put(ctl, WORLD, {"cmd": "stop", "reason": "finished"}, ep=episodes, t=0)
    return out


# -- one module ------------------------------------------------------------------------------------

def _module(recs: list[_Rec], cfg: RunConfig, run: str, mid: int) -> _Outbox:
    if cfg.learner == "centralized":
        raise ValueError("a centralized run has no module actors to verify; use --actor world")
    if cfg.learner != "local" and cfg.mode != "sync":
        raise ValueError("verify re-executes sync agreement; async rounds use whatever values had arrived "
                         "at each moment, which a trace does not hold")
    if cfg.learner != "local" and cfg.agree_time:
        raise ValueError(f"agree time budget {cfg.agree_time}s: rounds cut by a wall clock cannot be re-executed")
    tables = cfg.learner == "agree-all"
    push_sum = cfg.agreement == "push-sum"
    size = cfg.n_obs * N_ACTIONS if tables else 0
    alg = algorithm_code(cfg.agreement)
    learner = ModuleLearner(mid, cfg)
    out = _Outbox(run)
    k_act, k_agree, k_stats = keys.act(run, mid), keys.agree(run, mid), keys.stats(run, mid)
    out.put(k_stats, mid, {"r_used": 0.0, "rejects": 0, "ready": 1.0}, ep=0, t=0)
    values: dict[tuple[int, int], dict[int, np.ndarray]] = {}
    for r in recs:
        if r.kind == "agree" and r.msg is not None and r.msg.src == r.mid and r.msg.body["size"] == size:
            values.setdefault((r.msg.ep, r.msg.src), {}).setdefault(r.msg.t, body_to_vector(r.msg.body, size, push_sum))
    answered, ep_now = (-1, -1), 0
    for r in recs:
        m = r.msg
        if r.mid != mid or m is None or m.src != WORLD or m.ep < ep_now:
            continue
        if r.kind == "obs":
            if m.body["obs"] >= cfg.n_obs or (m.ep, m.t) <= answered:
                continue
            answered, ep_now = (m.ep, m.t), m.ep
            out.put(k_act, mid, {"a": learner.decide(m.body["obs"], bits_mask(m.body["mask"]))}, ep=m.ep, t=m.t)
        elif r.kind == "reward":
            body, ep = m.body, m.ep
            if len(body["pos"]) != 2 or len(body["npos"]) != 2 * len(body["nbrs"]):
                continue
            alpha = cfg.alpha_at(ep)
            if cfg.learner == "local":
                r_used = float(body["r"])
                learner.update(alpha * r_used)
            else:
                state = AgreementState(alg, float(body["r"]), learner.n_oa if tables else None,
                                       learner.e_oa if tables else None)
                nbrs = [int(j) for j in body["nbrs"]]
                degs = np.asarray(body["degs"], dtype=np.int64)
                pos = (int(body["pos"][0]), int(body["pos"][1]))
                npos = np.asarray(body["npos"], dtype=np.int64).reshape(-1, 2)
                history = [float(state.estimate()[0])]
                for k in range(cfg.rounds):
                    out.put(k_agree, mid, vector_to_body(state.x, len(nbrs), size, push_sum), ep=ep, t=k)
                    xs = [_round_value(values.get((ep, j), {}), k, state.x) for j in nbrs]
                    state.step(k, len(nbrs), degs, xs, pos, npos)
                    history.append(float(state.estimate()[0]))
                    if cfg.agree_eps and abs(history[-1] - history[-2]) < cfg.agree_eps:
                        break
                r_used = state.agreed_update(learner, alpha, int(body["n"]), cfg.n_obs)
            ep_now = ep + 1
            n_agree = out.seq.get(k_agree, 0)
            sent = out.seq.get(k_act, 0) + n_agree + out.seq[k_stats] + 1
            out.put(k_stats, mid, {"r_used": r_used, "rejects": 0, "agree_s": 0.0, "sent": float(sent),
                                   "agree_sent": float(n_agree), "decisions": float(learner.decisions)}, ep=ep, t=0)
    return out


def _round_value(got: dict[int, np.ndarray], k: int, own: np.ndarray) -> np.ndarray:
    """A neighbour's round-k value; as the actor does past its deadline: the latest older one, or our own."""
    if k in got:
        return got[k]
    older = [r for r in got if r < k]
    return got[max(older)] if older else own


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


def _compare(recs: list[_Rec], out: _Outbox, src: int, actor: str, notes: list[str]) -> Verdict:
    mine = set(out.seq)
    recorded: dict[tuple[str, int], tuple[int, str, dict[str, Any]]] = {}
    foreign = 0
    for where, r in enumerate(recs):
        if r.key not in mine:
            continue
        if r.doc is None or r.doc.get("src") != src or not isinstance(r.doc.get("seq"), int):
            foreign += 1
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
    run = _run_of(trace)
    n = cfg.n_modules
    recs = _index(trace, run, n)
    notes: list[str] = [] if trace.complete else [trace.problem]
    if actor == "world":
        return _compare(recs, _world(recs, cfg, run, notes), WORLD, actor, notes)
    head, _, tail = actor.partition("/")
    if head != "m" or not tail.isdigit() or not 0 <= int(tail) < n:
        raise ValueError(f"actor {actor!r} is invalid; use world or m/ID with ID in 0..{n - 1}")
    mid = int(tail)
    return _compare(recs, _module(recs, cfg, run, mid), mid, actor, notes)
