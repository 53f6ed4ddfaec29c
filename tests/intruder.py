"""A process that tries to disturb a run: subscribes to all its keys and publishes well-formed
world ``stop`` commands and module 0's ``act`` and ``agree`` messages, as they would be accepted
from their rightful senders. For the multi-host tests.

Usage: python intruder.py MODE ENDPOINT RUN --until FILE [--seconds S] [--certs DIR --role ROLE] [--star]
MODE: ``plain`` (TCP, no certificate), ``foreign`` (TLS with a certificate from another CA), or
``insider`` (TLS with the run's own certificate of ROLE, e.g. a module process's). Runs until FILE
exists (or S seconds), then prints ``received N`` (messages of the run it heard, not its own) and ``sent N``.
"""

import argparse
import asyncio
import dataclasses
import time
from pathlib import Path

import msgpack

from srmr_actors.transport import keys
from srmr_actors.transport.bus import Bus
from srmr_actors.transport.codec import WORLD, Header, encode
from srmr_actors.transport.config import Tls, zenoh_config
from srmr_actors.transport.network import session_config
from srmr_actors.transport.options import ActorOptions


def config(mode, endpoint, run, certs=None, role=None, star=False):
    if mode == "plain":
        return zenoh_config(connect=[endpoint])
    if mode == "foreign":
        d = Path(certs)
        return zenoh_config(connect=[endpoint], tls=Tls(d / "ca.pem", d / f"{role}.pem", d / f"{role}.key"))
    who = role if not role.startswith("modules-") else [int(i) for i in _ids(role)]
    opts = ActorOptions(run=run, tls=certs, **({"router": endpoint} if star else {"endpoint": endpoint}))
    return session_config(opts, who)


def _ids(role):
    out = []
    for part in role.removeprefix("modules-").split("_"):
        lo, _, hi = part.partition("-")
        out.extend(range(int(lo), int(hi or lo) + 1))
    return out


async def main(mode, endpoint, run, until, seconds, certs=None, role=None, star=False):
    received = sent = 0
    async with Bus(config(mode, endpoint, run, certs, role, star)) as bus:
        everything = bus.subscribe(keys.all_keys(run))
        end = time.monotonic() + seconds
        ep = 0
        own: set[int] = set()
        """Stamps of the intruder's own messages, which its own subscriber hears too."""
        top: dict[str, int] = {}
        """The highest seq heard per key: forgeries take the next ones, as a real sender would. An
        intruder that joined mid-run and has not yet heard the world's ctl (sent only at episode
        starts and ends) guesses its seq instead: the world sends two per episode, start first."""
        while time.monotonic() < end and not Path(until).exists():
            while len(everything):
                rec = await everything.get(1)
                doc = msgpack.unpackb(rec.payload)
                if doc["stamp"] in own:
                    continue
                received += 1
                ep = max(ep, int(doc["ep"]))
                top[rec.key] = max(top.get(rec.key, -1), int(doc["seq"]))
            for k, e in enumerate((ep, ep + 1)):
                stamp = time.time_ns() + k
                own.add(stamp)
                ctl, act = keys.world_ctl(run), keys.act(run, 0)
                head = Header(run, e, 0, WORLD, top.get(ctl, 2 * ep) + 1 + k, stamp)
                bus.put_raw(ctl, encode(head, {"cmd": "stop", "reason": "intruder"}))
                bus.put_raw(act, encode(dataclasses.replace(head, src=0, seq=top.get(act, -1) + 1 + k), {"a": 1}))
                sent += 2
            await asyncio.sleep(0.05)
    print(f"received {received}")
    print(f"sent {sent}")


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("mode", choices=["plain", "foreign", "insider"])
    p.add_argument("endpoint")
    p.add_argument("run")
    p.add_argument("--until", required=True)
    p.add_argument("--seconds", type=float, default=240)
    p.add_argument("--certs")
    p.add_argument("--role")
    p.add_argument("--star", action="store_true", help="ENDPOINT is the run's router")
    a = p.parse_args()
    asyncio.run(main(a.mode, a.endpoint, a.run, a.until, a.seconds, a.certs, a.role, a.star))
