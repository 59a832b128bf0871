"""A missing optional extra is named, with its install command, before any work starts."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from dropdagger.teaching import demo
from dropdagger.util import extras


def _without(monkeypatch: pytest.MonkeyPatch, *names: str) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(extras.importlib.util, "find_spec", lambda name, *a: None if name in names else real(name, *a))


def test_demo_video_without_imageio_names_the_extra_before_any_work(monkeypatch, tmp_path: Path) -> None:
    _without(monkeypatch, "imageio")
    with pytest.raises(ImportError, match=r"imageio.*pip install 'dropdagger\[notebooks\]'"):
        demo.demo(tmp_path / "out", video=True)
    assert not (tmp_path / "out").exists()


def test_training_an_expert_without_its_extra_is_named(monkeypatch, tmp_path: Path) -> None:
    from dropdagger.cli.train_expert import TrainConfig, train

    _without(monkeypatch, "sb3_contrib")
    with pytest.raises(ImportError, match=r"sb3_contrib.*pip install 'dropdagger\[train\]'"):
        train(TrainConfig(total_steps=10), tmp_path / "expert")
    assert not (tmp_path / "expert").exists()


def test_every_extra_is_installed_here_and_unknown_ones_are_refused() -> None:
    assert all(not extras.missing(name) for name in extras.EXTRAS)  # the test set-up installs `dev`
    with pytest.raises(ValueError, match="unknown extra 'gpu'"):
        extras.require("gpu", "x")
