"""The actor protocol without I/O: what the world and a module say and do, as data in, data out.

The world service and the module actors connect these objects to Zenoh; trace verify, render and
the tests drive the very same objects offline (docs/DESIGN.md §5, §6).
"""

from .activation import ACTIVATIONS, Activation, Free, Sequential, Snapshot
from .inbox import AgreementInbox, body_to_theta, body_to_vector, table_size, theta_to_body, vector_to_body
from .module_episode import READY_BODY, Agreement, ModuleCore, ThetaMixing, answer_turns
from .offline import play
from .world_episode import (
    ALL_LEGAL,
    Ask,
    Reward,
    WorldEpisode,
    end_body,
    skip_episodes,
    start_body,
    stop_body,
    turns_body,
)

__all__ = [
    "ACTIVATIONS", "ALL_LEGAL", "READY_BODY", "Activation", "Agreement", "AgreementInbox", "Ask", "Free",
    "ModuleCore", "Reward", "Sequential", "Snapshot", "ThetaMixing", "WorldEpisode", "answer_turns", "body_to_theta",
    "body_to_vector", "end_body", "play", "skip_episodes", "start_body", "stop_body", "table_size", "theta_to_body",
    "turns_body", "vector_to_body",
]
