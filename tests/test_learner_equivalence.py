"""The actor protocol, driven in one process, reproduces the compiled engine bit for bit (docs/DESIGN.md §1).

The world's and the modules' protocol objects -- the very ones the actors connect to Zenoh -- are
driven here without a network: every ask answered at once, every agreement round in lockstep. The
arithmetic is shown equal to ``engine.train`` before the network is involved.
"""

import numpy as np
import pytest

from srmr_actors.config import RunConfig
from srmr_actors.engine.blocks import train
from srmr_actors.engine.checkpoint import load_state, save_state
from srmr_actors.protocol import AgreementInbox, ModuleCore, WorldEpisode, play
from srmr_actors.protocol.virtual_time import agree_in_virtual_time
from srmr_actors.streams import world_rng


def protocol_run(cfg: RunConfig) -> np.ndarray:
    """theta of every module after cfg.episodes episodes of the actor protocol, played offline (async
    agreement: in virtual time, by the protocol's virtual-time driver)."""
    modules = [ModuleCore(i, cfg) for i in range(cfg.n_modules)]
    rng = world_rng(cfg.seed)
    for ep in range(cfg.episodes):
        world = WorldEpisode(cfg, ep, rng, alive=range(cfg.n_modules))
        play(world, lambda ask: modules[ask.module].act(ep, ask.t, ask.body)["a"])
        rewards, _ = world.rewards()
        if cfg.mode == "async":
            agree_in_virtual_time(cfg, ep, dict(enumerate(modules)), rewards)
            continue
        agreements = {rw.module: modules[rw.module].agreement(ep, rw.body) for rw in rewards}
        inbox = AgreementInbox(cfg)
        while not all(ag is None or ag.done() for ag in agreements.values()):
            for mid, ag in agreements.items():
                inbox.add(ep, mid, ag.wire_round, ag.outgoing())
            for ag in agreements.values():
                ag.take_round(inbox)
        for rw in rewards:
            modules[rw.module].update(ep, rw.body, agreements[rw.module])
        mixings = {rw.module: modules[rw.module].theta_mixing(ep, rw.body) for rw in rewards}
        while not all(mx is None or mx.done() for mx in mixings.values()):
            for mid, mx in mixings.items():
                inbox.add(ep, mid, mx.wire_round, mx.outgoing())
            for mx in mixings.values():
                mx.take_round(inbox)
        for mid, mx in mixings.items():
            if mx is not None:
                modules[mid].mix(mx)
    return np.array([m.learner.theta for m in modules])


@pytest.mark.parametrize("learner, alg", [
    ("local", "metropolis"),
    ("agree-reward", "metropolis"),
    ("agree-reward", "push-sum"),
    ("agree-all", "metropolis"),
    ("agree-all", "neighbors"),
    ("agree-all", "pairwise"),
    ("agree-all", "push-sum"),
])
def test_actor_protocol_equals_engine(learner, alg):
    cfg = RunConfig(shape="4x3", episodes=12, steps=15, learner=learner, agreement=alg, rounds=4, seed=9,
                    alpha=0.05, theta_rounds=0)
    engine = train(cfg).theta
    actors = protocol_run(cfg)
    np.testing.assert_array_equal(actors, engine)
    assert np.abs(engine).max() > 0


@pytest.mark.parametrize("learner, alg, theta_rounds", [
    ("agree-reward", "metropolis", 1),
    ("agree-reward", "push-sum", 2),
    ("agree-all", "metropolis", 1),
    ("agree-all", "metropolis", 3),
    ("agree-all", "neighbors", 2),
    ("agree-all", "pairwise", 3),
    ("agree-all", "push-sum", 1),
])
def test_actor_protocol_with_theta_mixing_equals_engine(learner, alg, theta_rounds):
    """theta rounds travel sparsely after the K rounds; the modules' tables match the kernel's bit for bit."""
    cfg = RunConfig(shape="4x3", episodes=12, steps=15, learner=learner, agreement=alg, rounds=4, seed=9,
                    alpha=0.05, theta_rounds=theta_rounds)
    engine = train(cfg).theta
    np.testing.assert_array_equal(protocol_run(cfg), engine)
    assert not np.array_equal(engine, train(cfg.replace(theta_rounds=0)).theta)


@pytest.mark.parametrize("alg, theta_rounds", [("metropolis", 1), ("pairwise", 0)])
def test_agreed_module_count_of_the_protocol_equals_the_engines(alg, theta_rounds):
    """The count shares ride in the agreement messages and carry over between episodes in both engines;
    the step they scale differs from the given count's until the shares have converged."""
    cfg = RunConfig(shape="4x3", episodes=12, steps=15, learner="agree-all", agreement=alg, rounds=4, seed=9,
                    alpha=0.05, theta_rounds=theta_rounds, module_count="agreed")
    engine = train(cfg)
    np.testing.assert_array_equal(protocol_run(cfg), engine.theta)
    assert not np.array_equal(engine.theta, train(cfg.replace(module_count="given")).theta)
    assert engine.count_share.sum() == pytest.approx(1.0) and (engine.count_share > 0).all()


@pytest.mark.parametrize("changes", [dict(), dict(prescreen=False), dict(learner="local", support="1hop")],
                         ids=["agree-all", "no-prescreen", "local-1hop"])
def test_snapshot_turns_of_the_protocol_equal_the_engines(changes):
    """Every module decides on the start-of-step lattice, the moves apply in the drawn order, each
    re-checked: the engine's snapshot turns are the world service's, bit for bit."""
    cfg = RunConfig(shape="4x3", episodes=12, steps=15, learner="agree-all", agreement="metropolis", rounds=4, seed=9,
                    alpha=0.05, activation="snapshot").replace(**changes)
    engine = train(cfg).theta
    np.testing.assert_array_equal(protocol_run(cfg), engine)
    assert not np.array_equal(engine, train(cfg.replace(activation="sequential")).theta)


@pytest.mark.parametrize("changes", [
    dict(agreement="metropolis", theta_rounds=1, agree_delay="exp:1ms", agree_loss=0.1, staleness=2),
    dict(agreement="push-sum", theta_rounds=1, agree_delay="uniform:0.5ms:3ms", agree_loss=0.2, staleness=1),
    dict(agreement="metropolis", theta_rounds=0, round_time="exp:0.5ms", staleness=0),
    dict(agreement="push-sum", theta_rounds=0, agree_delay="exp:5ms", staleness=0, round_time="1ms"),
    dict(agreement="pairwise", theta_rounds=2, agree_delay="exp:2ms", agree_loss=0.3, staleness=2),
    dict(agreement="metropolis", theta_rounds=1, agree_delay="exp:2ms", agree_eps=0.05, staleness=1),
    dict(learner="agree-reward", agreement="push-sum", theta_rounds=1, agree_delay="exp:3ms", agree_loss=0.1),
    dict(agreement="metropolis", theta_rounds=1, agree_delay="quantiles:0.2ms,0.3ms,0.5ms,1ms,4ms", agree_loss=0.1,
         round_time="quantiles:0.8ms,1ms,1.5ms", staleness=2),  # measured distributions (srmr trace timing)
])
def test_async_agreement_in_virtual_time_equals_the_protocol_driven_by_events(changes):
    """The compiled twin and the protocol's virtual-time driver: the same theta, bit for bit."""
    cfg = RunConfig(shape="4x3", episodes=6, steps=15, learner="agree-all", rounds=4, seed=9, alpha=0.05,
                    mode="async").replace(**changes)
    engine = train(cfg).theta
    actors = protocol_run(cfg)
    np.testing.assert_array_equal(actors, engine)
    synchronous = train(cfg.replace(mode="sync", agree_delay="0", round_time="0", agree_loss=0.0)).theta
    assert not np.array_equal(engine, synchronous)  # asynchrony changed what was learned


def test_agreed_module_counts_converge_to_the_live_count_and_resume_exactly(tmp_path):
    """Each module's estimate 1 / share reaches N, also after growth adds modules holding no share;
    a trial resumed from its checkpoint file carries the shares on; no module steps before its share
    has settled."""
    cfg = RunConfig(shape="4x3", episodes=400, steps=10, learner="agree-all", rounds=3, seed=4, alpha=0.05,
                    module_count="agreed", growth="3x2:150")
    ckpt = tmp_path / "checkpoint.npz"

    def keep_first(state):
        if not ckpt.exists():
            save_state(ckpt, state)

    whole = train(cfg, on_checkpoint=keep_first, checkpoint_every=152)  # 2 episodes after growth
    np.testing.assert_allclose(1.0 / whole.count_share, cfg.n_modules, rtol=1e-9)
    state = load_state(ckpt)
    assert state.done == 152 and np.ptp(state.count) > 1e-3  # the newcomers' shares have not caught up
    resumed = train(cfg, resume=state)
    np.testing.assert_array_equal(resumed.theta, whole.theta)
    np.testing.assert_array_equal(resumed.count_share, whole.count_share)
    first = cfg.replace(growth="", episodes=1)  # no share has settled after one episode: no step yet
    assert not train(first).theta.any() and train(first.replace(module_count="given")).theta.any()
