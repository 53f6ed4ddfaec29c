"""Where an actor run's CPU time goes, from a py-spy profile of ``srmr run`` (docs/PERFORMANCE.md).

usage: py-spy record --subprocesses --format raw -o PROFILE -- srmr run ...
       python -m tools.profile_summary PROFILE

Each sample is put in the first category whose pattern one of its frames matches, from the leaf up,
and in the role (world, modules, launcher) of the process it was taken in. A process's role is
known from any of its stacks that runs the world service or module actors; its zenoh callback
threads then count for it too.
"""

from __future__ import annotations

import re
import sys
from collections import Counter, defaultdict
from pathlib import Path

__all__ = ["CATEGORIES", "summarize"]

CATEGORIES: tuple[tuple[str, str], ...] = (
    ("zenoh put", r"Outbox\._send |publisher\.put"),
    ("encode", r"\bencode \(|Encoder\.encode|vector_to_body|Header\.__post_init__|packb"),
    ("decode/validate", r"\bdecode \(|body_to_vector|_check_range|_typed|unpackb"),
    ("decide", r"\.decide \("),
    ("learn/agree maths", r"learner\.py|agreement\.py|gaps\.py"),
    ("world rules", r"world/(lattice|episode|rules|actions)\.py"),
    ("zenoh callback", r"on_sample|_from_zenoh|_Handoff\.put"),
    ("loop hand-off", r"call_soon_threadsafe|_write_to_self|_read_from_self|_Handoff\._drain|Inbox\._push"),
    ("loop wait (epoll)", r"EpollSelector\.select"),
    ("asyncio bookkeeping", r"asyncio/|waiting\.py|Inbox\._next|Inbox\.get"),
    ("startup and imports", r"importlib|warm_up|_find_and_load|zenoh\.open|wait_for_mesh|wait_ready"),
)
_PATTERNS = [(name, re.compile(p)) for name, p in CATEGORIES]
_INDIRECT = "zenoh's callback thread"
"""zenoh-python runs a plain Python callable on a Python thread of its own; py-spy sees it waiting
in native code (it cannot tell that wait from work)."""
_ROLES = (("world", re.compile(r"world_service\.py|serve_world")),
          ("modules", re.compile(r"module_actor\.py|host_modules")))
_PHASES = (("turn", re.compile(r"on_obs|on_turns|_answer \(|_answer_turns|on_acts?|_advance|_play \(|serve_acts|_sequential|"
                            r"_snapshot|_ask \(")),
           ("agreement", re.compile(r"serve_modules|_take_values|_step \(|take_reward|_agree|finish_episode|_rounds|_end_of_episode")))


def _parse(path: Path) -> list[tuple[str, list[str], int]]:
    out = []
    for line in path.read_text().splitlines():
        stack, _, count = line.rpartition(" ")
        if not stack or not count.isdigit():
            continue
        frames = stack.split(";")
        procs = [f for f in frames if f.startswith("process ")]
        pid = procs[-1].split(":")[0] if procs else "?"
        out.append((pid, [f for f in frames if not f.startswith("process ")], int(count)))
    return out


def summarize(path: Path) -> dict[str, Counter]:
    """Samples per role and category, and per role, phase (turn, agreement) and category."""
    samples = _parse(path)
    role_of: dict[str, str] = {}
    for pid, frames, _ in samples:
        text = ";".join(frames)
        for role, pattern in _ROLES:
            if pid not in role_of and pattern.search(text):
                role_of[pid] = role
    root = samples[0][0] if samples else "?"
    table: dict[str, Counter] = defaultdict(Counter)
    for pid, frames, count in samples:
        role = role_of.get(pid, "launcher" if pid == root else "other")
        if frames and frames[-1].startswith("Thread.run (threading"):
            category = _INDIRECT  # a thread inside native code only: zenoh's own callback thread
        else:
            category = next((name for frame in reversed(frames) for name, p in _PATTERNS if p.search(frame)), "other")
        table[role][category] += count
        text = ";".join(frames)
        phase = next((name for name, p in _PHASES if p.search(text)), None)
        if phase is not None:
            table[f"{role}, {phase}"][category] += count
    return table


def main(argv: list[str]) -> int:
    if len(argv) != 1 or not Path(argv[0]).is_file():
        print("usage: python -m tools.profile_summary PROFILE (py-spy --format raw output)", file=sys.stderr)
        return 2
    table = summarize(Path(argv[0]))
    for role in ("world", "modules", "world, turn", "modules, turn", "modules, agreement"):
        total = sum(table[role].values())
        print(f"{role}: {total} samples")
        for name, n in table[role].most_common():
            print(f"  {name:<22} {n:>7} {100 * n / max(total, 1):5.1f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
