"""A person as the expert: the command a user interface sets, or a scripted stand-in."""

from __future__ import annotations

import numpy as np
import pytest

from dropdagger import experts
from dropdagger.experts.person import PersonExpert, ScriptedPerson


def test_the_person_gives_the_current_command_clipped() -> None:
    person = PersonExpert({"pose": (3,)}, (1,), -1.0, 1.0)
    obs = {"pose": np.zeros((2, 3))}
    np.testing.assert_array_equal(person.batch(obs), [[0.0], [0.0]])
    person.command = 2.5
    np.testing.assert_array_equal(person.batch(obs), [[1.0], [1.0]])
    with pytest.raises(ValueError, match="finite"):
        person.command = float("nan")


def test_the_scripted_person_reacts_late_and_shakily() -> None:
    planner = experts.load("dubins_room")
    person = ScriptedPerson(planner, delay=2, noise=0.0)
    poses = [np.array([[50.0, 50.0, a]]) for a in (0.0, 1.0, 2.0, 3.0)]
    person.begin_episodes(np.array([7]), {"pose": poses[0]})
    given = [person.batch({"pose": p}, np.array([7]))[0, 0] for p in poses]
    truth = [planner.batch({"pose": p})[0, 0] for p in poses]
    assert given[:2] == [truth[0], truth[0]] and given[2:] == truth[:2]  # two steps late
    facing_the_exit = {"pose": np.array([[50.0, 50.0, np.pi / 2]])}  # the planner drives straight: 0 rad/s
    assert planner.batch(facing_the_exit)[0, 0] == 0.0
    shaky = ScriptedPerson(planner, delay=0, noise=0.2, seed=1)
    shaky.begin_episodes(np.array([0]), facing_the_exit)
    assert 0 < abs(shaky.batch(facing_the_exit, np.array([0]))[0, 0]) < 1
    with pytest.raises(ValueError, match="delay"):
        ScriptedPerson(planner, delay=-1)
