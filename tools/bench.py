"""``srmr bench``: printed speed figures (docs/DESIGN.md §8); targets are judged here, not in timed tests."""

from __future__ import annotations

import math

from srmr_actors.engine.bench import TWIN_SETUP, async_cost, engine_speed, floor_rate

__all__ = ["bench", "shape_for"]


def shape_for(modules: int) -> str:
    """The squarest W x H rectangle (W >= H) with exactly this many modules; 15 -> 5x3."""
    h = max(d for d in range(1, int(math.isqrt(modules)) + 1) if modules % d == 0)
    return f"{modules // h}x{h}"


def bench(modules: str = "15,100,1000", episodes: int = 2000, actors: bool = False, tls: bool = False,
          json_path: str | None = None, async_episodes: int = 0, cases: str | None = None) -> None:
    if json_path is not None and not actors:
        raise ValueError("--json writes the actor figures; add --actors")
    from .bench_actors import pick_cases

    picked = pick_cases(cases)
    counts = [int(m) for m in modules.split(",") if m.strip()]
    floor = floor_rate()
    print(f"floor kernel (bare cached-softmax decision loop): {floor / 1e6:.2f} M decisions/s")
    print(f"{'shape':>8} {'modules':>7} {'episodes':>8} {'seconds':>8} {'M dec/s':>8} {'ratio':>6} {'warmup s':>8}")
    for n in counts:
        eps = max(5, episodes * 15 // n)
        s = engine_speed(shape_for(n), eps)
        print(f"{s.shape:>8} {s.modules:>7} {s.episodes:>8} {s.seconds:>8.2f} "
              f"{s.decisions_per_second / 1e6:>8.2f} {s.decisions_per_second / floor:>6.2f} {s.warmup_seconds:>8.2f}")
    if async_episodes:
        sync, later = async_cost(async_episodes)
        setup = ", ".join(f"{k} {v}" for k, v in TWIN_SETUP.items())
        print(f"5x3 {setup}, {async_episodes:,} episodes: sync {sync.seconds:.1f} s, async in virtual time "
              f"{later.seconds:.1f} s: {later.seconds / sync.seconds:.2f}x (target: at most 3x)")
    if actors:
        from .bench_actors import bench_actors
        from .bench_view import bench_view

        bench_actors(tls=tls, json_path=json_path, cases=picked)
        bench_view()
