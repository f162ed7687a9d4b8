"""The world around the vehicles: actors with collision shapes, contacts, and the scene for the log."""

from pathlib import Path

from mavfleet.autopilot.jit import register_jit_sources

register_jit_sources(Path(__file__).parent)  # its rigid bodies are jitted, built from the autopilot's maths too

from mavfleet.sitl.world.actors import ActorSpec, parse_actor  # noqa: E402
from mavfleet.sitl.world.shapes import Shape  # noqa: E402
from mavfleet.sitl.world.world import ContactEvent, ContactParams, World, WorldSpec, parse_world  # noqa: E402

__all__ = ["ActorSpec", "ContactEvent", "ContactParams", "Shape", "World", "WorldSpec", "parse_actor", "parse_world"]
