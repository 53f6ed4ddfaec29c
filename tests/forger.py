"""One forged, well-formed message into a running run, at the moment it would do harm (for tests).

Usage: python forger.py ENDPOINT RUN ATTACK STEPS SECONDS
ATTACK is one of:
  future-obs    an obs to module 0 from the world's sender id with ep = 2**62
  huge-reward   a reward to module 0 with r = 1e300, for the episode after the one starting (module 0
                takes rewards for its episode and the next: the copy is judged on its value however
                late a loaded machine runs the forger)
  replay-ready  module 0's seq-0 "ready" stats again, once the forger hears a reward to module 0,
                naming the episode after that one (the world takes reports for its episode and the
                next: the copy is judged as a replay however late a loaded machine runs the forger)
  replay-agree  module 0's newest agreement value, republished as soon as it is heard, for three
                values in turn (its own process knows those bytes as its own: each copy must still
                be refused as a replay; three, so that one lands while its episode is current
                however late a loaded machine runs the forger)
  stop          a world/ctl stop with the world's sender id
  act           an action for module 0 that it did not choose
  stranger-acts module 0's process answering a batch of turns for module 5, which another process hosts
Prints "sent ATTACK" once the message is out at that moment, or, if the forger never hears the run
(an authenticated run refuses its session), "missed ATTACK" after SECONDS of publishing it blindly
(for episode 1) every 0.1 s.
"""

import asyncio
import sys
import time

import numpy as np

from srmr_actors.protocol import READY_BODY
from srmr_actors.transport import keys
from srmr_actors.transport.bus import Bus
from srmr_actors.transport.codec import WORLD, Header, Reject, decode, encode
from srmr_actors.transport.config import zenoh_config
from srmr_actors.transport.messages import CTL, REWARD


def forged(run: str, attack: str, ep: int, steps: int, captured: bytes | None) -> tuple[str, bytes]:
    now = time.time_ns()
    if attack == "future-obs":
        return keys.obs(run, 0), encode(Header(run, 2**62, 0, WORLD, 1, now), {"obs": 5, "mask": 511, "turn": 0})
    if attack == "huge-reward":
        body = {"r": 1e300, "nbrs": np.array([1], np.int32), "degs": np.array([2], np.int32), "n": 2,
                "pos": np.array([0, 0], np.int32), "npos": np.array([1, 0], np.int32)}
        return keys.reward(run, 0), encode(Header(run, ep + 1, steps, WORLD, ep + 1, now), body)
    if attack == "replay-ready":  # the header and body of module 0's first message, for the next episode
        return keys.stats(run, 0), encode(Header(run, ep + 1, 0, 0, 0, now), READY_BODY)
    if attack == "replay-agree":
        return keys.agree(run, 0), captured
    if attack == "stop":  # for the next episode, with a seq the world has not used yet: it lands whenever it comes
        return keys.world_ctl(run), encode(Header(run, ep + 1, 0, WORLD, 2 * ep + 3, now),
                                           {"cmd": "stop", "reason": "x"})
    if attack == "act":
        return keys.act(run, 0), encode(Header(run, ep, 0, 0, 0, now), {"a": 0})
    if attack == "stranger-acts":  # on module 0's process's key, with a seq it has not used yet
        return keys.acts(run, 0), encode(Header(run, ep, 0, 0, 2**40, now),
                                         {"mods": np.array([5], np.int32), "actions": np.array([0], np.int32)})
    raise SystemExit(f"unknown attack {attack!r}")


async def main(endpoint: str, run: str, attack: str, steps: int, seconds: float) -> None:
    async with Bus(zenoh_config(connect=[endpoint])) as bus:
        ctl = bus.subscribe(keys.world_ctl(run))
        rewards = bus.subscribe(keys.reward(run, 0))
        captured = None
        if attack in ("replay-ready", "replay-agree"):
            try:
                if attack == "replay-ready":  # an episode has been played
                    ep = decode((await rewards.get(seconds)).payload, REWARD, run=run, senders={WORLD},
                                limits={"n_modules": 1 << 16}).ep  # any run size will do here
                    bus.put_raw(*forged(run, attack, ep, steps, captured))
                else:
                    values = bus.subscribe(keys.agree(run, 0))
                    for _ in range(3):
                        captured = (await values.get(seconds)).payload
                        while len(values):  # the newest, not a backlog
                            captured = (await values.get(seconds)).payload
                        bus.put_raw(*forged(run, attack, 0, steps, captured))
                        await asyncio.sleep(0.05)
            except TimeoutError:
                print(f"missed {attack}", flush=True)
                return
            await asyncio.sleep(0.5)
            print(f"sent {attack}", flush=True)
            return
        at = 1
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            try:
                rec = await ctl.get(0.1)
                while len(ctl):  # act on the newest, not on a backlog
                    rec = await ctl.get(0.1)
                m = decode(rec.payload, CTL, run=run, senders={WORLD})
            except TimeoutError:
                if attack in ("stop", "act"):
                    bus.put_raw(*forged(run, attack, 1, steps, captured))
                continue
            except Reject:
                continue
            if m.body["cmd"] == "start" and m.ep >= at:
                bus.put_raw(*forged(run, attack, m.ep, steps, captured))
                await asyncio.sleep(0.5)
                print(f"sent {attack}", flush=True)
                return
            if m.body["cmd"] == "stop":
                break
    print(f"missed {attack}", flush=True)


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), float(sys.argv[5])))
