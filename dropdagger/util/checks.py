"""Argument checks shared by the library and its tasks (`dropdagger.tasks.checks`, the lowest
layer, so the tasks need nothing of the library): one message style, naming the value and what
was expected."""

from dropdagger.tasks.checks import boolean, boolean_array, finite_array, integer, interval, is_integer, is_real, real

__all__ = ["boolean", "boolean_array", "finite_array", "integer", "interval", "is_integer", "is_real", "real"]
