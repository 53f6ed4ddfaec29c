"""A foreign process that floods a run's keys with bad messages (docs/DESIGN.md §9), for tests.

Usage: python foreign_publisher.py ENDPOINT RUN N_MODULES SECONDS
Publishes, on every key kind, malformed msgpack, a wrong version, another run id, an unknown sender,
a stale episode, out-of-range values and an oversized payload, until the world says stop.
Prints one line per kind with the number sent.
"""

import asyncio
import sys
import time

import msgpack

from srmr_actors.transport import keys
from srmr_actors.transport.bus import Bus
from srmr_actors.transport.codec import Reject, decode
from srmr_actors.transport.config import zenoh_config
from srmr_actors.transport.messages import CTL


def header(run, ep, t, src, v=1):
    return {"v": v, "run": run, "ep": ep, "t": t, "src": src, "seq": 0, "stamp": time.time_ns()}


def bodies(n):
    """A plausible body per key kind, and an out-of-range variant."""
    ok = {
        "ctl": {"cmd": "stop", "reason": "intruder"},
        "obs": {"obs": 5, "mask": 511, "turn": 0},
        "act": {"a": 3},
        "reward": {"r": 1.0, "nbrs": b"", "degs": b"", "n": n, "pos": b"\x00" * 8, "npos": b""},
        "agree": {"deg": 2, "r": 100.0, "w": 1.0, "idx": b"", "n_val": b"", "e_val": b"", "size": 0},
        "stats": {"r_used": 0.0, "rejects": 0},
    }
    bad = {
        "ctl": {"cmd": "explode"},
        "obs": {"obs": 99999, "mask": 511, "turn": 0},
        "act": {"a": 42},
        "reward": {"r": 1.0, "nbrs": (10 * n).to_bytes(4, "little"), "degs": b"\x01\x00\x00\x00", "n": n,
                   "pos": b"\x00" * 8, "npos": b"\x00" * 8},
        "agree": {"deg": 2, "r": 1.0, "w": 1.0, "idx": (10**6).to_bytes(4, "little"), "n_val": b"\x00" * 8,
                  "e_val": b"\x00" * 8, "size": 4608},
        "stats": {"r_used": 0.0, "rejects": -1},
    }
    return ok, bad


async def main(endpoint, run, n, seconds):
    sent = dict.fromkeys(["msgpack", "version", "run", "sender", "episode", "range", "oversized"], 0)
    ok, bad = bodies(n)
    targets = [("ctl", keys.world_ctl(run), -1)]
    for mid in range(n):
        for kind in ("obs", "act", "reward", "agree", "stats"):
            src = -1 if kind in ("obs", "reward") else mid
            targets.append((kind, getattr(keys, kind)(run, mid), src))
    async with Bus(zenoh_config(connect=[endpoint])) as bus:
        ctl = bus.subscribe(keys.world_ctl(run))
        ep = 0
        rounds = 0
        heard = False  # the oversized payloads go out once the world runs (everyone subscribed), then every 20 rounds
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            while len(ctl):
                try:
                    m = decode((await ctl.get(1)).payload, CTL, run=run, senders={-1}, min_ep=ep)
                except Reject:
                    continue  # our own garbage, echoed back
                ep = m.ep
                if not heard:
                    heard, rounds = True, 0
                if m.body["cmd"] == "stop" and m.body.get("reason") != "intruder":
                    end = 0
            for kind, key, src in targets:
                def put(payload, what):
                    bus.put_raw(key, payload)
                    sent[what] += 1

                put(b"\xc1\x00garbage", "msgpack")
                put(msgpack.packb({**header(run, ep, 0, src, v=99), **ok[kind]}), "version")
                put(msgpack.packb({**header("intruder", ep, 0, src), **ok[kind]}), "run")
                put(msgpack.packb({**header(run, ep, 0, 10 * n + 7), **ok[kind]}), "sender")
                if ep >= 1:
                    put(msgpack.packb({**header(run, ep - 1, 0, src), **ok[kind]}), "episode")
                put(msgpack.packb({**header(run, ep, 0, src), **bad[kind]}), "range")
                if heard and rounds % 20 == 0:
                    put(b"\x00" * (2 << 20), "oversized")
            rounds += 1
            await asyncio.sleep(0.05)
    for kind, count in sent.items():
        print(kind, count)


if __name__ == "__main__":
    asyncio.run(main(sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])))
