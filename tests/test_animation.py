"""Rollouts as animations and the demo: frames show who acted; the files play."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dropdagger import experts, rules, tasks
from dropdagger.results import animation
from dropdagger.teaching import demo
from dropdagger.novice import Novice, NoviceConfig


def test_frames_show_who_acted_and_the_files_play(tmp_path: Path) -> None:
    expert = experts.load("dubins_room")
    alone = animation.record("dubins_room/exit", expert, seed=1, size=(120, 160))
    strip = alone[0].shape[0] - 120  # the caption's strip above the render: nothing drawn over the room
    assert len(alone) >= 30 and alone[0].shape[1:] == (160, 3) and 12 <= strip and alone[0].shape[0] % 2 == 0
    room = tasks.load("dubins_room", "exit", task_kwargs={"random": 0}).physics.render(120, 160, camera_id=0)
    shown = animation.captioned(room, "novice", 3, 0.0, 0.4, 0.6, gauge=True)
    assert (shown[-120:] == room).all() and shown.shape[0] % 2 == 0  # the room whole, its exit in view
    assert tuple(alone[5][1, 80]) == animation.EXPERT_RGB  # the band's colour: the expert acted
    novice = Novice(100, 1, NoviceConfig(hidden=(8,), dropout=0.1), seed=0)
    mixed = animation.record("dubins_room/exit", expert, novice, rules.ExpertLabelsOnly(), seed=1, size=(120, 160))
    assert tuple(mixed[3][1, 80]) == animation.NOVICE_RGB
    gauge = animation.record("dubins_room/exit", expert, novice, rules.DropoutDAgger(p=0.6), seed=1, size=(120, 160),
                             every=5)
    assert len(gauge) >= 2 and {f.shape for f in gauge} == {gauge[0].shape}  # one size: the gauge's rows always there
    assert gauge[0].shape[0] > alone[0].shape[0]
    pytest.importorskip("imageio_ffmpeg")
    import imageio.v2 as imageio

    video = animation.animate(tmp_path / "room.mp4", alone, fps=10)
    reader = imageio.get_reader(video)
    assert reader.count_frames() == len(alone) and reader.get_meta_data()["size"] == (160, alone[0].shape[0])
    gif = animation.animate(tmp_path / "room.gif", alone[:10])
    assert len(imageio.mimread(gif)) == 10
    with pytest.raises(ValueError, match="mp4 or .gif"):
        animation.animate(tmp_path / "room.avi", alone)


def test_demo_draws_both_tasks(tmp_path: Path) -> None:
    written = demo.demo(tmp_path, seed=0)
    assert [p.name for p in written] == ["dubins_room.png", "half_cheetah.png"]
    assert all(p.stat().st_size > 10_000 for p in written)


@pytest.mark.slow
def test_demo_videos(tmp_path: Path) -> None:
    written = demo.demo(tmp_path, seed=0, video=True)
    assert {p.name for p in written} >= {"dubins_room.mp4", "half_cheetah.mp4"}
    import imageio.v2 as imageio

    assert imageio.get_reader(tmp_path / "half_cheetah.mp4").count_frames() == 101
    assert np.asarray(imageio.get_reader(tmp_path / "dubins_room.mp4").get_data(0)).ndim == 3


@pytest.mark.parametrize("height, width", [(60, 80), (96, 128), (240, 320), (480, 640)])
def test_captions_fit_the_frame_and_read_on_any_background(height: int, width: int) -> None:
    """White caption on the band of who acted, clear of the picture and of the frame's edge."""
    from dropdagger.results.animation import NOVICE_RGB, annotate

    sky = np.full((height, width, 3), (235, 240, 255), np.uint8)  # a pale sky, as behind the cheetah
    frame = annotate(sky, "novice", 123, -45.6, 0.42, 0.6)
    in_band = (frame[:, 0] == NOVICE_RGB).all(axis=1)
    band = frame[: int(np.argmin(in_band))]  # the rows down to the first one the band does not reach
    assert len(band) >= 12  # the caption's band is at least 12 px high
    assert (band > 200).all(axis=-1).any()  # white text on it
    assert (band[:, -3:] == NOVICE_RGB).all()  # nothing runs off the right edge


def test_stamp_writes_its_text_in_the_lower_left_corner() -> None:
    from dropdagger.results.animation import stamp

    frame = stamp(np.full((120, 160, 3), 230, np.uint8), "x = 12.5 m")
    changed = (frame != 230).any(axis=-1)
    rows, cols = np.nonzero(changed)
    assert rows.min() > 120 // 2 and cols.max() < 160 // 2  # only the lower-left corner
    assert (frame[changed] > 200).all(axis=-1).any() and (frame[changed] < 40).all(axis=-1).any()  # white on dark


@pytest.mark.parametrize("call, match", [
    (lambda e: animation.record("dubins_room/exit", None), "needs an expert, a novice or both"),
    (lambda e: animation.record("dubins_room/exit", e, every=0), "every must be an integer >= 1, got 0"),
    (lambda e: animation.animate("room.gif", [np.zeros((4, 4, 3))], fps=0), "fps must be a positive number"),
])
def test_bad_recording_settings_name_the_value(call, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        call(experts.load("dubins_room"))


def test_a_scheduled_rules_frames_show_its_threshold_at_the_epoch(tmp_path: Path, monkeypatch) -> None:
    import dataclasses
    from typing import ClassVar

    @dataclasses.dataclass
    class Halving(rules.DropoutDAgger):
        id: ClassVar[str] = "halving"

        def threshold_at(self, epoch: int) -> float:
            return self.p * 0.5**epoch

    shown = []
    real = animation.annotate
    monkeypatch.setattr(animation, "annotate", lambda *args, **kw: shown.append(args[5]) or real(*args, **kw))
    novice = Novice(100, 1, NoviceConfig(hidden=(8,), dropout=0.1), seed=0)
    animation.record("dubins_room/exit", experts.load("dubins_room"), novice, Halving(p=0.6), seed=1, epoch=2,
                     size=(60, 80), every=50)
    assert shown and set(shown) == {0.15}
    frames = [np.zeros((8, 8, 3), np.uint8)] * 2
    assert animation.animate(tmp_path / "upper.GIF", frames).exists()  # the suffix in any case
