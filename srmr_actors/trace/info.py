"""What a trace holds (``srmr trace info``): keys, counts, time span and gaps, recomputed from the
messages themselves, so a trace whose recorder was killed (no closing summary) is described too."""

from __future__ import annotations

from ..transport import keys
from .gaps import SeqTracker
from .header import peek
from .reader import Trace
from .schemas import channel_schema

__all__ = ["format_info", "trace_info"]


def _listing_order(key: str) -> tuple:
    """The world's keys, then each module's by module number (m/2 before m/10), then keys not of srmr."""
    try:
        _, kind, mid = keys.parse(key)
    except ValueError:
        return (2, 0, key)
    return (0, 0, kind) if mid is None else (1, mid, kind)


def trace_info(trace: Trace) -> dict:
    """Per key (world first, then by module number): schema name, message count and first/last receive
    time; overall span, gaps and undecodable payloads."""
    gaps = SeqTracker()
    per_key: dict[str, dict[str, int]] = {}
    undecodable = 0
    for m in trace.messages:
        entry = per_key.setdefault(m.key, {"schema": (channel_schema(m.key) or ("-",))[0], "messages": 0,
                                           "first_ns": m.log_ns, "last_ns": m.log_ns})
        entry["messages"] += 1
        entry["first_ns"] = min(entry["first_ns"], m.log_ns)
        entry["last_ns"] = max(entry["last_ns"], m.log_ns)
        head = peek(m.payload)
        if head is None:
            undecodable += 1
        else:
            gaps.add(m.key, head.src, head.seq)
    first = min((e["first_ns"] for e in per_key.values()), default=0)
    last = max((e["last_ns"] for e in per_key.values()), default=0)
    return {"path": str(trace.path), "complete": trace.complete, "problem": trace.problem,
            "messages": len(trace.messages),
            "keys": dict(sorted(per_key.items(), key=lambda kv: _listing_order(kv[0]))), "first_ns": first,
            "last_ns": last, "span_s": (last - first) / 1e9, "missing": gaps.missing,
            "gapped_streams": {k: v for k, v in gaps.report().items() if v["missing"]},
            "undecodable": undecodable, "metadata": sorted(trace.metadata),
            "dropped_by_recorder": trace.recording.get("dropped_by_recorder")}


def format_info(info: dict) -> str:
    """The report as text: a header, a table of one row per key (its schema, messages, and the time from
    its first to its last message), then the gaps."""
    rate = info["messages"] / info["span_s"] if info["span_s"] > 0 else 0.0
    lines = [(f"{info['path']}: {info['messages']} messages on {len(info['keys'])} keys over "
              f"{info['span_s']:.3f} s ({rate:.0f} messages/s)"),
             f"  file: {'complete' if info['complete'] else 'INCOMPLETE: ' + info['problem']}",
             f"  metadata: {', '.join(info['metadata']) or '-'}"]
    width = max((len(k) for k in info["keys"]), default=3)
    schema_width = max((len(e["schema"]) for e in info["keys"].values()), default=6)
    lines.append(f"  {'key':<{width}}  {'schema':<{schema_width}}  {'messages':>8}  {'first to last':>13}")
    for key, e in info["keys"].items():
        lines.append(f"  {key:<{width}}  {e['schema']:<{schema_width}}  {e['messages']:>8}  "
                     f"{(e['last_ns'] - e['first_ns']) / 1e9:11.3f} s")
    dropped = info["dropped_by_recorder"]
    lines.append(f"  gaps: {info['missing']} missing seqs in {len(info['gapped_streams'])} streams; "
                 f"undecodable payloads: {info['undecodable']}; dropped by the recorder: "
                 f"{'unknown (no closing summary)' if dropped is None else dropped}")
    for stream, g in info["gapped_streams"].items():
        lines.append(f"    {stream}: {g['missing']} missing of seqs 0..{g['top']}")
    return "\n".join(lines)
