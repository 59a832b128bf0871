"""`dropdagger run`'s options for every DAgger and novice setting, generated from the config
dataclasses (`DaggerConfig`, `NoviceConfig`): the option's name, type, help (the field's own
docstring) and default come from the field, so a setting added there is on the command line."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
from collections.abc import Sequence

from dropdagger.loop.config import EVAL_POLICIES, DaggerConfig
from dropdagger.novice.config import DEVICES, LOSSES, NoviceConfig

DAGGER, NOVICE = DaggerConfig, NoviceConfig
NESTED = ("novice", "task_kwargs")
"""DaggerConfig's fields that are no single option (the novice's settings have their own;
task parameters are --task-kwarg)."""
CHOICES = {"eval_policy": EVAL_POLICIES, "loss": LOSSES, "device": DEVICES}
DEFAULT_WORDS = {"eval_episodes": "--episodes", "dropout_inputs": "by the observation's size", "train_steps": "none",
                 "module": "the MLP"}
"""Defaults said in words where the field's value would not tell a reader."""
EXCLUSIVE = ("train_epochs", "train_steps")
"""Settings of which one option may be given (steps replace passes)."""


def fields(cls: type) -> list[dataclasses.Field]:
    """The fields of `cls` that are options."""
    return [f for f in dataclasses.fields(cls) if f.name not in NESTED]


def names(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls))


def field_docs(cls: type) -> dict[str, str]:
    """Each field's docstring (the string under it in the class body), its first sentence."""
    docs = {}
    body = ast.parse(inspect.getsource(cls)).body[0].body
    for node, after in zip(body, body[1:]):
        if (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant) and isinstance(after.value.value, str)):
            text = " ".join(after.value.value.split())
            docs[node.target.id] = text.split(". ")[0].rstrip(".")
    return docs


def _kind(field: dataclasses.Field) -> dict:
    """argparse keywords for the field's annotation."""
    kind = str(field.type).replace(" ", "").removesuffix("|None")
    simple = {"int": int, "float": float, "str": str}
    if kind == "bool":
        return {"action": argparse.BooleanOptionalAction}
    if kind in simple:
        return {"type": simple[kind], "choices": CHOICES.get(field.name)}
    if kind == "tuple[int,...]":
        return {"type": int, "nargs": "+", "metavar": "N"}
    if kind == "tuple[float,float]":
        return {"type": float, "nargs": 2, "metavar": "X"}
    raise TypeError(f"{field.name}: no command-line form for a setting of type {field.type}")


def add_options(parser: argparse.ArgumentParser, cls: type, title: str) -> None:
    """One option per field of `cls` in a group `title`; an option not given stays None, so the
    preset's or the library's value holds."""
    group = parser.add_argument_group(title)
    exclusive = group.add_mutually_exclusive_group() if set(EXCLUSIVE) & set(names(cls)) else group
    docs = field_docs(cls)
    for field in fields(cls):
        default = DEFAULT_WORDS.get(field.name, _shown(field.default))
        text = f"{docs.get(field.name, field.name.replace('_', ' '))} (default {default})".replace("%", "%%")
        target = exclusive if field.name in EXCLUSIVE else group
        target.add_argument(f"--{field.name.replace('_', '-')}", default=None, help=text,
                            **{k: v for k, v in _kind(field).items() if v is not None})


def _shown(value: object) -> str:
    return " ".join(map(str, value)) if isinstance(value, Sequence) and not isinstance(value, str) else str(value)
