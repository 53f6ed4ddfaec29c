"""The protocol objects on their own: no network, no clock (docs/DESIGN.md §2, §5)."""

from types import SimpleNamespace

import numpy as np
import pytest

from srmr_actors.actors.module_actor import HeldValues, OwnValues
from srmr_actors.actors.world_service import WorldService, module_ranges
from srmr_actors.config import RunConfig
from srmr_actors.protocol import (
    AgreementInbox,
    ModuleCore,
    WorldEpisode,
    answer_turns,
    play,
    theta_to_body,
    turns_body,
    vector_to_body,
)
from srmr_actors.streams import world_rng
from srmr_actors.transport.codec import Encoder, Reject, decode
from srmr_actors.transport.messages import AGREE
from world import Lattice, turn_order

CFG = RunConfig(shape="4x3", episodes=2, steps=6, learner="agree-all", rounds=3, seed=5)


def _episode(cfg: RunConfig = CFG, alive=None) -> WorldEpisode:
    return WorldEpisode(cfg, 0, world_rng(cfg.seed), alive=range(cfg.n_modules) if alive is None else alive)


def _highest_legal(ep: WorldEpisode, module: int) -> int:
    return int(np.flatnonzero(ep.lattice.legal_mask(module))[-1])


def test_sequential_asks_one_module_at_a_time_on_the_lattice_as_it_is_at_its_turn():
    ep = _episode()
    shape = CFG.final_shape
    lat = Lattice(shape.cells, shape.terrain)
    rng = world_rng(CFG.seed)
    moved = 0
    for _ in range(CFG.steps):
        for turn, i in enumerate(turn_order(rng.random(CFG.n_modules))):
            asks = ep.next_asks()
            assert [(a.module, a.body["turn"], a.body["obs"], a.body["mask"]) for a in asks] == \
                [(int(i), turn, lat.observe(int(i)), lat.legal_bits(int(i)))]
            a = _highest_legal(ep, int(i))
            ep.answer(int(i), asks[0].t, a)
            moved += lat.step(int(i), a)
    assert ep.next_asks() is None
    assert moved > 0 and np.array_equal(ep.lattice.positions, lat.positions) and ep.missed == 0


def test_snapshot_asks_everyone_on_the_start_of_step_lattice_and_rechecks_each_answer():
    ep = _episode(CFG.replace(activation="snapshot"))
    before = ep.lattice.positions.copy()
    asks = ep.next_asks()
    assert sorted(a.module for a in asks) == list(range(CFG.n_modules))
    assert [a.body["turn"] for a in asks] == list(range(CFG.n_modules))
    start = Lattice(before)
    assert all(a.body["obs"] == start.observe(a.module) for a in asks)
    for a in asks:  # moves legal on the snapshot, applied one by one with legality re-checked
        ep.answer(a.module, a.t, _highest_legal(ep, a.module))
    ep.next_asks()
    assert ep.missed == 0 and not np.array_equal(ep.lattice.positions, before)
    assert len({tuple(p) for p in ep.lattice.positions}) == CFG.n_modules  # no two modules in one cell


def test_an_answer_that_is_not_awaited_is_rejected_and_a_missing_one_is_a_nop():
    ep = _episode()
    (ask,) = ep.next_asks()
    other = (ask.module + 1) % CFG.n_modules
    with pytest.raises(Reject, match="not awaited"):
        ep.answer(other, ask.t, 0)
    with pytest.raises(Reject, match="not awaited"):
        ep.answer(ask.module, ask.t + 1, 0)
    before = ep.lattice.positions.copy()
    (nxt,) = ep.next_asks()  # no answer came: module ask.module did NOP
    assert ep.missed == 1 and np.array_equal(ep.lattice.positions, before)
    with pytest.raises(Reject, match="not awaited"):
        ep.answer(ask.module, ask.t, 3)  # too late


def test_dead_modules_are_not_asked_and_their_drop_ends_the_wait():
    alive = set(range(CFG.n_modules)) - {3}
    ep = _episode(CFG.replace(activation="snapshot"), alive=alive)
    asks = ep.next_asks()
    assert 3 not in {a.module for a in asks} and not ep.answered
    for a in asks:
        if a.module != 5:
            ep.answer(a.module, a.t, 0)
    assert not ep.answered
    alive.discard(5)
    ep.drop(5)
    assert ep.answered
    rewards, _ = ep.rewards()
    assert {rw.module for rw in rewards} == alive
    assert all(3 not in rw.body["nbrs"] and rw.body["n"] == len(alive) for rw in rewards)


def test_free_activation_is_timed_and_cannot_be_played_offline():
    ep = _episode(CFG.replace(activation="free"))
    assert ep.timed
    with pytest.raises(ValueError, match="wall-clock"):
        play(ep, lambda ask: 0)
    ep = _episode(CFG.replace(activation="free"))
    batches = 0
    while (asks := ep.next_asks()) is not None:
        batches += 1
        for a in asks:
            ep.answer(a.module, a.t, 0)
    assert batches == CFG.steps and not ep.awaiting


def test_a_module_answers_each_turn_once_and_agrees_from_its_inbox():
    core = ModuleCore(0, CFG)
    assert set(core.act(0, 0, {"obs": 5, "mask": 511, "turn": 0})) == {"a"}
    with pytest.raises(Reject, match="already answered"):
        core.act(0, 0, {"obs": 5, "mask": 511, "turn": 0})
    with pytest.raises(Reject, match="obs"):
        core.act(0, 1, {"obs": CFG.n_obs, "mask": 511, "turn": 0})
    reward = {"r": 2.0, "nbrs": np.array([1]), "degs": np.array([1]), "n": 2, "pos": np.array([0, 0]),
              "npos": np.array([1, 0])}
    with pytest.raises(Reject, match="npos"):
        core.agreement(0, {**reward, "npos": np.array([1, 0, 2, 0])})
    ag = core.agreement(0, reward)
    inbox = AgreementInbox(CFG)
    neighbour = np.zeros_like(ag.state.x)  # a neighbour with reward 0 and empty tables
    inbox.add(0, 1, 0, vector_to_body(neighbour, 1, inbox.size, False))
    assert ag.outgoing()["r"] == 2.0
    ag.take_round(inbox)
    assert ag.round == 1 and ag.estimate == pytest.approx(1.0)  # metropolis, two modules: the mean
    ag.take_round(inbox)  # round 1 of the neighbour is late: its round-0 value stands in
    assert ag.estimate == pytest.approx(0.5)
    with pytest.raises(Reject, match="round"):
        inbox.add(0, 1, CFG.rounds + CFG.theta_rounds, vector_to_body(neighbour, 1, inbox.size, False))
    assert core.update(0, reward, ag) == pytest.approx(0.5)
    assert CFG.theta_rounds == 1 and core.episode == 0  # theta rounds of episode 0 still to come
    mixing = core.theta_mixing(0, reward)
    assert mixing.wire_round == CFG.rounds
    theta = core.learner.theta.copy()
    assert np.abs(theta).max() > 0 and mixing.outgoing()["idx"].size == np.count_nonzero(theta)
    inbox.add(0, 1, mixing.wire_round, theta_to_body(np.zeros(theta.size), 1, False))  # a neighbour at theta 0
    mixing.take_round(inbox)
    assert mixing.done()
    core.mix(mixing)
    np.testing.assert_allclose(core.learner.theta, theta / 2)  # metropolis, two modules: the mean
    assert core.episode == 1


def test_with_the_module_count_agreed_the_count_share_travels_and_its_absence_is_refused():
    cfg = CFG.replace(module_count="agreed")
    core = ModuleCore(0, cfg)
    assert core.count_share == 1.0 and ModuleCore(1, cfg).count_share == 0.0  # module 0 holds it all
    reward = {"r": 2.0, "nbrs": np.array([1]), "degs": np.array([1]), "n": 2, "pos": np.array([0, 0]),
              "npos": np.array([1, 0])}
    ag = core.agreement(0, reward)
    body = ag.outgoing()
    assert body["c"] == 1.0
    inbox = AgreementInbox(cfg)
    with pytest.raises(Reject, match="count share"):
        inbox.add(0, 1, 0, {k: v for k, v in body.items() if k != "c"})
    inbox.add(0, 1, 0, {**body, "c": 0.0, "r": 0.0})
    ag.take_round(inbox)
    assert ag.count_share == pytest.approx(0.5)  # metropolis, two modules: the mean
    wire = decode(Encoder("r1", 0).encode(0, 0, 1, 0, body), AGREE, run="r1", senders={0},
                  limits={"n_modules": 12})
    assert wire.body["c"] == 1.0  # the wire schema takes the field


def test_own_values_file_what_this_process_sent_once_and_forget_what_the_shim_dropped():
    body = vector_to_body(np.array([2.5, 1.0, 0.0, 3.0, 0.0]), deg=2, size=2, push_sum=False)
    payload = Encoder("r1", 4).encode(7, 3, 11, 0, body)
    own = OwnValues("r1")
    own.keep(payload, 7, 3, 4, 11, body)
    m = own.take(payload)
    wire = decode(payload, AGREE, run="r1", senders={4}, limits={"n_modules": 15})
    assert (m.ep, m.t, m.src, m.seq) == (wire.ep, wire.t, wire.src, wire.seq)
    assert m.body.keys() == wire.body.keys()
    assert all(np.array_equal(m.body[k], wire.body[k]) for k in body)
    assert own.take(payload) is None  # a second copy of the same bytes is a replay: it is decoded and refused
    own.keep(payload, 7, 3, 4, 11, body)
    own.prune(8)
    assert own.take(payload) is not None  # the previous episode's late values may still come back
    own.keep(payload, 7, 3, 4, 11, body)
    own.prune(9)
    assert own.take(payload) is None


def test_held_values_wait_undecoded_for_a_neighbour_and_expire_with_their_episode():
    held = HeldValues()
    held.hold(3, 5, "a")
    held.hold(9, 5, "b")
    held.hold(3, 6, "c")
    assert held.release({4}) == [] and len(held) == 3
    assert held.release({3}) == [(3, 5, "a"), (3, 6, "c")]  # arrival order, with the floor each was heard at
    assert held.release({3}) == [] and len(held) == 1
    held.hold(9, 6, "d")
    assert len(held) == 2  # heard at floor 5: episode 6 at most, still current at floor 6
    held.hold(9, 7, "e")
    assert held.release({9}) == [(9, 6, "d"), (9, 7, "e")]  # "b" (floor 5) was dropped at floor 7


def test_module_ranges_name_many_modules_in_a_short_line():
    assert module_ranges([5]) == "module 5"
    assert module_ranges([1, 3]) == "modules 1, 3 (2 modules)"
    late = list(range(40, 100)) + list(range(3, 18))
    assert module_ranges(late) == "modules 3-17, 40-99 (75 modules)"
    assert module_ranges(range(0, 2000, 2)) == "modules 0, 2, 4, 6, 8, 10, 12, 14, ... (1000 modules)"


def test_a_batch_goes_as_one_turns_message_answered_per_process_and_taken_whole_or_not_at_all():
    ep = _episode(CFG.replace(activation="snapshot"))
    asks = ep.next_asks()
    body = turns_body(asks)
    assert list(body["mods"]) == [a.module for a in asks] and turns_body(asks[:1]) is None  # one: as its obs
    mine = {i: ModuleCore(i, CFG) for i in (0, 2, 4)}
    acts, refused = answer_turns(mine, 0, 0, body)
    assert sorted(acts["mods"]) == [0, 2, 4] and refused == []
    again, refused = answer_turns(mine, 0, 0, body)  # a repeated batch: every turn is already answered
    assert again is None and [r.kind for r in refused] == ["episode"] * 3
    mods, actions = acts["mods"].tolist(), acts["actions"].tolist()
    with pytest.raises(Reject):
        ep.answer_many(mods + [mods[0]], 0, actions + [actions[0]])  # a module twice: none is taken
    assert ep.answers == {}
    ep.answer_many(mods, 0, actions)
    assert ep.answers == dict(zip(mods, actions)) and not ep.answered
    with pytest.raises(Reject):
        ep.answer_many([1, 0], 0, [0, 0])  # module 0 answered already: module 1's is not taken either
    assert 1 not in ep.answers


def test_the_end_of_episode_barrier_follows_the_run_size_and_what_it_measured():
    deadline = WorldService.barrier_deadline.fget
    world = SimpleNamespace(opts=SimpleNamespace(barrier_deadline=30.0), longest_barrier=0.0, n=15)
    assert deadline(world) == 30.0
    world.n = 1000
    assert deadline(world) == 60.0  # before any barrier: 0.06 s per module
    world.longest_barrier = 4.0
    assert deadline(world) == 30.0  # measured: three times the longest, never under the flag's
    world.longest_barrier = 19.0
    assert deadline(world) == 57.0
