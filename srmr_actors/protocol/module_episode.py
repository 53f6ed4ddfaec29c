"""A module's side of the protocol, as data in and data out (docs/DESIGN.md §3, §4, §5).

:class:`ModuleCore` turns an observation into an action and, after the episode, a reward into an
:class:`Agreement`: the rounds that turn neighbours' values into the agreed update, then (with theta
mixing) a :class:`ThetaMixing`: the rounds on theta after it. Nothing here
waits, sends or reads a clock; the module actor over Zenoh and trace verify drive the same objects.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from world.actions import bits_mask

from ..config import RunConfig
from ..learning.agreement import algorithm_code
from ..learning.agreement_vector import count_index, module_count
from ..learning.learner import AgreementState, ModuleLearner, RobustPushSum, episode_vector
from .inbox import AgreementInbox, table_size, theta_to_body, vector_to_body
from .reject import Reject

__all__ = ["Agreement", "ModuleCore", "READY_BODY", "ThetaMixing", "answer_turns"]

READY_BODY = {"r_used": 0.0, "rejects": 0, "ready": 1.0}
"""The stats message that tells the world a module is subscribed and meshed."""


class _Rounds:
    """Agreement rounds of one module after one episode, over the lattice the episode ended in.

    Each round: send :meth:`outgoing`, then take the neighbours' values from the inbox, all of wire
    round k (:meth:`take_round`, sync) or the freshest each has sent (:meth:`take_latest`, async)."""

    first_round = 0
    """Wire round number of this agreement's first round."""

    def __init__(self, cfg: RunConfig, episode: int, body: dict, values: np.ndarray, tables: bool) -> None:
        self.cfg, self.episode = cfg, episode
        self.push_sum = cfg.agreement == "push-sum"
        self.robust = cfg.mode == "async" and self.push_sum
        """Asynchronous push-sum runs on running sums, so lost or late mass is not lost for good."""
        self.nbrs = [int(j) for j in body["nbrs"]]
        self.state = RobustPushSum(values, len(self.nbrs), tables) if self.robust \
            else AgreementState(algorithm_code(cfg.agreement), values, tables)
        self.degs = np.asarray(body["degs"], dtype=np.int64)
        self.pos = (int(body["pos"][0]), int(body["pos"][1]))
        self.npos = np.asarray(body["npos"], dtype=np.int64).reshape(-1, 2)
        self.round = 0

    @property
    def wire_round(self) -> int:
        """The round number this round's messages carry."""
        return self.first_round + self.round

    def _pairing_round(self) -> int:
        """The round index that picks pairwise agreement's matching."""
        return self.round

    def outgoing(self) -> dict:
        """This round's agree message body (push-sum over loss: the running sums)."""
        return self._body(self.state.emit() if self.robust else self.state.x)

    def _body(self, x: np.ndarray) -> dict:
        raise NotImplementedError

    def take_round(self, inbox: AgreementInbox) -> None:
        """Round k+1 from the neighbours' round-k values (late ones: their latest, or our own)."""
        xs = inbox.round_values(self.episode, self.wire_round, self.nbrs, self.state.x)
        self._mix(xs)

    def take_latest(self, inbox: AgreementInbox) -> None:
        """A partially asynchronous round with the freshest value each neighbour has sent."""
        latest = [inbox.latest(self.episode, j, self.wire_round) for j in self.nbrs]
        if self.robust:
            for j, got in zip(self.nbrs, latest):
                if got is not None:
                    self.state.absorb(j, *got)
            self._next()
        else:
            self._mix([got[1] if got is not None else self.state.x for got in latest])

    def _mix(self, xs: list[np.ndarray]) -> None:
        self.state.step(self._pairing_round(), len(self.nbrs), self.degs, xs, self.pos, self.npos)
        self._next()

    def _next(self) -> None:
        self.round += 1


class Agreement(_Rounds):
    """One module's agreement after one episode on the reward (and the counter tables, agree-all)."""

    def __init__(self, cfg: RunConfig, episode: int, body: dict, learner: ModuleLearner,
                 count_share: float | None = None) -> None:
        self.size = table_size(cfg)
        self.counted = count_share is not None
        n_oa, e_oa = (learner.n_oa, learner.e_oa) if self.size else (None, None)
        super().__init__(cfg, episode, body, episode_vector(float(body["r"]), n_oa, e_oa, count_share),
                         n_oa is not None)
        self.estimates = [self.estimate]
        """The reward estimate before the first round and after each."""

    @property
    def estimate(self) -> float:
        return float(self.state.estimate()[0])

    @property
    def count_share(self) -> float:
        """The agreed count share (``module_count`` agreed)."""
        return float(self.state.estimate()[count_index(self.size)])

    def _body(self, x: np.ndarray) -> dict:
        return vector_to_body(x, len(self.nbrs), self.size, self.push_sum, self.counted)

    def _next(self) -> None:
        super()._next()
        self.estimates.append(self.estimate)

    def done(self, elapsed_s: float = 0.0) -> bool:
        """K rounds done; or, after a round, the time budget spent or the estimate moved less than epsilon."""
        cfg = self.cfg
        if self.round >= cfg.rounds:
            return True
        if self.round == 0:
            return False
        if cfg.agree_time and elapsed_s >= cfg.agree_time:
            return True
        return bool(cfg.agree_eps) and abs(self.estimates[-1] - self.estimates[-2]) < cfg.agree_eps


class ThetaMixing(_Rounds):
    """theta mixing (docs/DESIGN.md §3): after its update, a module's M agreement rounds on theta itself.

    The vector is the whole table (rows no module has changed are zero everywhere and stay zero, so
    only changed rows travel); its wire rounds follow the episode's K, and pairwise agreement pairs
    by round ep * M + m, as the in-process engine does."""

    def __init__(self, cfg: RunConfig, episode: int, body: dict, learner: ModuleLearner) -> None:
        self.first_round = cfg.rounds
        super().__init__(cfg, episode, body, learner.theta.ravel(), False)

    def _pairing_round(self) -> int:
        return self.episode * self.cfg.theta_rounds + self.round

    def _body(self, x: np.ndarray) -> dict:
        return theta_to_body(x, len(self.nbrs), self.push_sum)

    def done(self, elapsed_s: float = 0.0) -> bool:
        """M rounds done."""
        return self.round >= self.cfg.theta_rounds

    def theta(self, shape: tuple[int, int]) -> np.ndarray:
        """The mixed table (push-sum: sums over weight)."""
        return self.state.estimate().reshape(shape)


class ModuleCore:
    """One module across episodes: its learner, the episode it is in, the last turn it answered."""

    def __init__(self, mid: int, cfg: RunConfig) -> None:
        self.mid, self.cfg = mid, cfg
        self.learner = ModuleLearner(mid, cfg)
        self.count_share = (1.0 if mid == 0 else 0.0) if cfg.module_count == "agreed" else None
        """``module_count`` agreed: this module's share of the count, carried from episode to episode
        (module 0 starts with all of it; Metropolis and pairwise rounds keep the shares' sum, 1)."""
        self.episode = 0
        self._answered = (-1, -1)

    @property
    def agrees(self) -> bool:
        """Every learner but ``local`` agrees with its neighbours before its update."""
        return self.cfg.learner != "local"

    def act(self, ep: int, t: int, obs: dict) -> dict:
        """The act body answering observation body ``obs`` of (ep, t), with one draw from this module's
        stream; Reject an observation out of range or a turn already answered."""
        if obs["obs"] >= self.cfg.n_obs:
            raise Reject("range", f"obs {obs['obs']} >= {self.cfg.n_obs}")
        if (ep, t) <= self._answered:
            raise Reject("episode", f"turn (ep {ep}, t {t}) is already answered")
        self._answered = (ep, t)
        self.episode = ep
        return {"a": self.learner.decide(obs["obs"], bits_mask(obs["mask"]))}

    def agreement(self, ep: int, reward: dict) -> Agreement | None:
        """The agreement that follows reward body ``reward`` of episode ep (None for the local learner,
        which does not agree); Reject a reward whose positions do not fit its neighbour list."""
        if len(reward["pos"]) != 2 or len(reward["npos"]) != 2 * len(reward["nbrs"]):
            raise Reject("schema", "pos needs 2 entries and npos 2 per neighbour")
        return Agreement(self.cfg, ep, reward, self.learner, self.count_share) if self.agrees else None

    @property
    def mixes(self) -> bool:
        """Whether theta rounds follow each update (agreeing learners with theta_rounds > 0)."""
        return self.agrees and self.cfg.theta_rounds > 0

    def theta_mixing(self, ep: int, reward: dict) -> ThetaMixing | None:
        """The theta rounds that follow this episode's update (None: no theta mixing in this run)."""
        return ThetaMixing(self.cfg, ep, reward, self.learner) if self.mixes else None

    def mix(self, mixing: ThetaMixing) -> None:
        """Take theta as the finished theta rounds left it; the module is in the next episode."""
        self.learner.set_theta(mixing.theta(self.learner.theta.shape))
        self.episode = mixing.episode + 1

    def update(self, ep: int, reward: dict, agreement: Agreement | None = None) -> float:
        """The end-of-episode GAPS update, from the local reward or from the agreed estimates; returns
        the reward it used. The module is in episode ep + 1 afterwards, or after its theta mixing if
        it mixes (until then its neighbours' theta rounds of episode ep are still to come)."""
        alpha = self.cfg.alpha_at(ep)
        if agreement is None:
            r_used = float(reward["r"])
            self.learner.update(alpha * r_used)
        else:
            n = float(reward["n"])
            if self.count_share is not None:
                share = agreement.count_share
                n = module_count(self.count_share, share)
                self.count_share = share
            r_used = agreement.state.agreed_update(self.learner, alpha, n, self.cfg.n_obs)
        if not self.mixes:
            self.episode = ep + 1
        return r_used

    def report(self, r_used: float, *, rejects: int, agree_s: float, sent: int, agree_sent: int) -> dict:
        """The end-of-episode stats body the world's barrier waits for."""
        return {"r_used": r_used, "rejects": rejects, "agree_s": agree_s, "sent": float(sent),
                "agree_sent": float(agree_sent), "decisions": float(self.learner.decisions)}


def answer_turns(cores: Mapping[int, ModuleCore], ep: int, t: int, turns: dict) -> tuple[dict | None, list[Reject]]:
    """A process's ACTS body answering the TURNS body ``turns`` of (ep, t) for the modules of
    ``cores`` it names (None: it names none of them, or none could answer), and the refusals of
    the turns that could not be answered (each as :meth:`ModuleCore.act` refused it)."""
    mods, actions, refused = [], [], []
    for i, view, mask, turn in zip(turns["mods"].tolist(), turns["views"].tolist(), turns["masks"].tolist(),
                                   turns["turns"].tolist()):
        core = cores.get(i)
        if core is None:
            continue
        try:
            actions.append(core.act(ep, t, {"obs": view, "mask": mask, "turn": turn})["a"])
        except Reject as exc:
            refused.append(exc)
            continue
        mods.append(i)
    body = {"mods": np.array(mods, np.int32), "actions": np.array(actions, np.int32)} if mods else None
    return body, refused
