"""The README's examples run as written: its Python blocks execute, its commands parse."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest

README = (Path(__file__).resolve().parent.parent / "README.md").read_text()
BLOCKS = re.findall(r"```(\w+)\n(.*?)```", README, flags=re.S)


def test_the_python_examples_run(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    python = [code for lang, code in BLOCKS if lang == "python"]
    assert len(python) >= 2
    for code in python:
        exec(compile(code, "README.md", "exec"), {"__name__": "__readme__"})  # noqa: S102
    printed = capsys.readouterr().out
    assert "epoch 2: safety" in printed and "novice acted on" in printed


def test_the_commands_parse() -> None:
    from dropdagger.cli import build_parser

    parser = build_parser()
    commands = [line.split("#")[0].strip() for lang, code in BLOCKS if lang == "bash" for line in code.splitlines()]
    commands = [c for c in commands if c.startswith("dropdagger ")]
    assert len(commands) >= 6
    for command in commands:
        words = shlex.split(command)[1:]
        if "--help" in words:
            continue
        try:
            parser.parse_args(words)
        except SystemExit as err:  # argparse exits on a bad command line
            pytest.fail(f"README command does not parse: {command} ({err})")
