"""What a trace holds (``srmr trace info``): keys, counts, time span and gaps, recomputed from the
messages themselves, so a trace whose recorder was killed (no closing summary) is described too."""

from __future__ import annotations

from .gaps import SeqTracker
from .header import peek
from .reader import Trace

__all__ = ["format_info", "trace_info"]


def trace_info(trace: Trace) -> dict:
    """Per key: message count and first/last receive time; overall span, gaps and undecodable payloads."""
    gaps = SeqTracker()
    per_key: dict[str, dict[str, int]] = {}
    undecodable = 0
    for m in trace.messages:
        entry = per_key.setdefault(m.key, {"messages": 0, "first_ns": m.log_ns, "last_ns": m.log_ns})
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
            "messages": len(trace.messages), "keys": dict(sorted(per_key.items())), "first_ns": first,
            "last_ns": last, "span_s": (last - first) / 1e9, "missing": gaps.missing,
            "gapped_streams": {k: v for k, v in gaps.report().items() if v["missing"]},
            "undecodable": undecodable, "metadata": sorted(trace.metadata),
            "dropped_by_recorder": trace.recording.get("dropped_by_recorder")}


def format_info(info: dict) -> str:
    """The report as text: a header, one labelled line per key (messages, and the time from its first
    to its last message), then the gaps."""
    rate = info["messages"] / info["span_s"] if info["span_s"] > 0 else 0.0
    lines = [(f"{info['path']}: {info['messages']} messages on {len(info['keys'])} keys over "
              f"{info['span_s']:.3f} s ({rate:.0f} messages/s)"),
             f"  file: {'complete' if info['complete'] else 'INCOMPLETE: ' + info['problem']}",
             f"  metadata: {', '.join(info['metadata']) or '-'}"]
    width = max((len(k) for k in info["keys"]), default=3)
    lines.append(f"  {'key':<{width}}  {'messages':>8}  {'first to last':>11}")
    for key, e in info["keys"].items():
        lines.append(f"  {key:<{width}}  {e['messages']:>8}  {(e['last_ns'] - e['first_ns']) / 1e9:11.3f} s")
    dropped = info["dropped_by_recorder"]
    lines.append(f"  gaps: {info['missing']} missing seqs in {len(info['gapped_streams'])} streams; "
                 f"undecodable payloads: {info['undecodable']}; dropped by the recorder: "
                 f"{'unknown (no closing summary)' if dropped is None else dropped}")
    for stream, g in info["gapped_streams"].items():
        lines.append(f"    {stream}: {g['missing']} missing of seqs 0..{g['top']}")
    return "\n".join(lines)
