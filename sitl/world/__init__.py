"""The world around the vehicles: actors with collision shapes, contacts, and the scene for the log."""

from mavfleet.sitl.world.actors import ActorSpec, parse_actor
from mavfleet.sitl.world.shapes import Shape
from mavfleet.sitl.world.world import ContactEvent, ContactParams, World, WorldSpec, parse_world

__all__ = ["ActorSpec", "ContactEvent", "ContactParams", "Shape", "World", "WorldSpec", "parse_actor", "parse_world"]
