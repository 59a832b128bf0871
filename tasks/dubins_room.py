"""Placeholder while the Dubins room is written (replaced by the real domain)."""
from dm_control.utils import containers
SUITE = containers.TaggedTasks()
