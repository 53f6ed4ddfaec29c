"""The world's side of one episode, as data in and data out (docs/DESIGN.md §2, §5).

A :class:`WorldEpisode` knows whom to ask what, applies the answers it is given under the run's
activation model and writes the reward messages; it never waits and never sends. Its drivers: the
world service over Zenoh, trace verify and render offline (:func:`~.offline.play`), and the tests.
"""

from __future__ import annotations

from collections.abc import Callable, Collection
from typing import NamedTuple

import numpy as np

from world import Lattice, turn_order
from world.actions import N_ACTIONS

from ..config import RunConfig
from .activation import ACTIVATIONS, Ask
from .reject import Reject

__all__ = ["ALL_LEGAL", "Ask", "Reward", "WorldEpisode", "end_body", "skip_episodes", "start_body",
           "stop_body", "turns_body"]

ALL_LEGAL = (1 << N_ACTIONS) - 1
"""The wire mask with every action legal (bit a is action a): what a module gets without pre-screening."""


class Reward(NamedTuple):
    """A reward message to send to ``module`` at the end of the episode."""

    module: int
    body: dict


def start_body(n: int, rounds: int) -> dict:
    """world/ctl: an episode of ``n`` modules starts; its agreement rounds on the reward are t < ``rounds``."""
    return {"cmd": "start", "n": n, "rounds": rounds}


def end_body(reward: float) -> dict:
    """world/ctl: the episode ended with this global reward (every module's update is in)."""
    return {"cmd": "end", "reward": reward}


def stop_body(reason: str) -> dict:
    """world/ctl: the run is over, and why."""
    return {"cmd": "stop", "reason": reason[:200]}


def turns_body(asks: list[Ask]) -> dict | None:
    """The body of the one TURNS message that sends a batch of asks (all of one timestep), or None
    for a batch of one, which goes as its module's OBS: as cheap, and read by one process only."""
    if len(asks) < 2:
        return None
    return {"mods": np.array([a.module for a in asks], np.int32),
            "views": np.array([a.body["obs"] for a in asks], np.int32),
            "masks": np.array([a.body["mask"] for a in asks], np.int32),
            "turns": np.array([a.body["turn"] for a in asks], np.int32)}


def skip_episodes(cfg: RunConfig, rng: np.random.Generator, count: int) -> None:
    """Advance the world's stream past ``count`` episodes' turn-order draws (one per module per timestep)."""
    for _ in range(count * cfg.steps):
        rng.random(cfg.n_modules)


class WorldEpisode:
    """One episode's lattice and turns. ``alive`` is read at every ask (the driver may change it)."""

    def __init__(self, cfg: RunConfig, episode: int, rng: np.random.Generator, alive: Collection[int],
                 on_timestep: Callable[["WorldEpisode"], None] | None = None) -> None:
        shape = cfg.final_shape
        self.cfg, self.episode, self.rng, self.alive = cfg, episode, rng, alive
        self.n, self.steps = shape.n, cfg.steps
        self.lattice = Lattice(shape.cells, shape.terrain, support=cfg.support, support_rule=cfg.support_rule)
        self.start = self.lattice.positions.copy()
        self.activation = ACTIVATIONS[cfg.activation]
        self.awaiting: dict[int, int] = {}
        """module -> timestep whose answer is awaited."""
        self.answers: dict[int, int] = {}
        self.arrived: list[int] = []
        self.missed = 0
        """Turns asked and applied without an answer (deadline passed, or the module died)."""
        self.steps_done = 0
        self.on_timestep = on_timestep
        """Called after every timestep's moves: where a driver shows or publishes frames."""
        self._batches = self.activation.play(self)

    @property
    def timed(self) -> bool:
        """Batches end on a wall-clock tick (free activation), not when answered."""
        return self.activation.timed

    # -- what the driver calls ------------------------------------------------------------------
    def next_asks(self) -> list[Ask] | None:
        """Apply the answers the last batch got, and return the next observations to send (None: played)."""
        return next(self._batches, None)

    def answer(self, module: int, t: int, action: int) -> None:
        """Take module's answer for timestep t; Reject one that is not awaited."""
        if self.awaiting.get(module) != t:
            raise Reject("episode", f"answer for (ep {self.episode}, t {t}) is not awaited")
        del self.awaiting[module]
        self.answers[module] = action
        self.arrived.append(module)

    def answer_many(self, modules: list[int], t: int, actions: list[int]) -> None:
        """Take a batch's answers (a module process's ACTS): all of them, or, if any is not awaited
        (or a module is named twice), none and Reject."""
        if len(set(modules)) != len(modules) or any(self.awaiting.get(i) != t for i in modules):
            raise Reject("episode", f"answers for (ep {self.episode}, t {t}) are not all awaited")
        for i, a in zip(modules, actions):
            self.answer(i, t, a)

    @property
    def answered(self) -> bool:
        """No answer is awaited any more (dead modules are dropped with :meth:`drop`)."""
        return not self.awaiting

    def drop(self, module: int) -> None:
        """A module went away: stop waiting for it (its turns become NOP)."""
        self.awaiting.pop(module, None)

    def rewards(self, values: np.ndarray | None = None) -> tuple[list[Reward], float]:
        """The reward message of each live module, and the global reward (their mean over all modules).

        A module's reward is its eastward displacement, or ``values[i]`` when given (agreement on
        fixed values, without turns). Neighbours and degrees count live modules only."""
        pos = self.lattice.positions
        r = (pos[:, 0] - self.start[:, 0]).astype(np.float64) if values is None else values
        live = set(self.alive)
        out = []
        for i in sorted(live):
            nbrs = [j for j in self.lattice.neighbors(i) if j in live]
            degs = [len([k for k in self.lattice.neighbors(j) if k in live]) for j in nbrs]
            out.append(Reward(i, {
                "r": float(r[i]), "nbrs": np.array(nbrs, np.int32), "degs": np.array(degs, np.int32),
                "n": len(live), "pos": pos[i].astype(np.int32), "npos": pos[nbrs].astype(np.int32).ravel()}))
        return out, float(r.mean())

    # -- what the activation models call ---------------------------------------------------------
    def draw_order(self) -> list[int]:
        """This timestep's turn order, from the world's stream (one draw per module, dead or alive)."""
        return [int(i) for i in turn_order(self.rng.random(self.n))]  # as many draws as skip_episodes skips

    def ask(self, t: int, ids: list[int], turns: list[int]) -> list[Ask]:
        """Timestep t's observations of the modules ``ids`` (their turns ``turns``), on the lattice as it is."""
        lat = self.lattice
        if len(ids) == 1:  # a sequential turn: two scalar calls cost less than building arrays for one
            obs, masks = [lat.observe(ids[0])], [lat.legal_bits(ids[0]) if self.cfg.prescreen else ALL_LEGAL]
        else:
            obs, masks = (a.tolist() for a in lat.turn_views(ids, self.cfg.prescreen))
        for i in ids:
            self.awaiting[i] = t
        return [Ask(i, t, {"obs": o, "mask": m, "turn": turn}) for i, o, m, turn in zip(ids, obs, masks, turns)]

    def apply(self, ids: list[int]) -> None:
        """Move the modules ``ids`` by their answers, in order (NOP without one)."""
        actions = []
        for i in ids:
            self.awaiting.pop(i, None)
            a = self.answers.pop(i, None)
            if a is None:
                self.missed += 1
                a = 0
            actions.append(a)
        if len(ids) == 1:
            self.lattice.step(ids[0], actions[0])
        else:
            self.lattice.step_many(ids, actions)

    def take_arrived(self) -> list[int]:
        """The modules that answered since the last call, in arrival order."""
        arrived, self.arrived = self.arrived, []
        return arrived

    def end_timestep(self) -> None:
        self.steps_done += 1
        if self.on_timestep is not None:
            self.on_timestep(self)

    def forget_all(self) -> None:
        """The episode's turns are over: late answers are no longer awaited."""
        self.awaiting.clear()
        self.answers.clear()
