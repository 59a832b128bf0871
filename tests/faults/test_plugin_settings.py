"""A plugin's own settings and writes, however it holds them: a rule that makes the arrays it is
handed writable again and writes is refused by name (the loop's labels are untouched either way),
and an expert's private setting or a rule subclass's own attribute is part of the run's identity,
so a folder never returns another setting's records."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from dropdagger import dagger, experts, rules
from dropdagger.loop.config import DaggerConfig
from dropdagger.loop.runs import RunFolderError
from dropdagger.novice import NoviceConfig

TASK = "dubins_room/exit"
TINY = DaggerConfig(epochs=1, episodes=2, eval_episodes=2, novice=NoviceConfig(train_epochs=1, hidden=(8,)))


@pytest.fixture(scope="module")
def expert():
    return experts.load("dubins_room")


@dataclasses.dataclass
class _Unlocks(rules.BehaviorCloning):
    """Makes its copy of the expert's actions writable again, as torch's warning invites."""

    which: str = "expert_action"

    def novice_acts(self, q):
        array = getattr(q, self.which)
        array.setflags(write=True)
        array[...] = 0
        return np.zeros(len(q.expert_action), dtype=bool)


@pytest.mark.parametrize("which", ["expert_action", "novice_observation", "novice_action"])
def test_a_rule_that_unlocks_and_writes_its_arrays_is_refused_by_name(expert, which: str) -> None:
    with pytest.raises(ValueError, match=rf"rule 'behavior_cloning' \(.*_Unlocks\) wrote into q\.{which}: .*copy one"):
        dagger.run(TASK, expert, _Unlocks(which=which), TINY, seed=0)


def test_a_rule_that_only_unlocks_its_arrays_runs_as_its_parent(expert) -> None:
    @dataclasses.dataclass
    class Unlocks(rules.BehaviorCloning):
        def novice_acts(self, q):
            q.novice_observation.setflags(write=True)  # silences torch.from_numpy's warning; writes nothing
            return super().novice_acts(q)

    plain = dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0)
    ours = dagger.run(TASK, expert, Unlocks(), TINY, seed=0)
    assert [r["safety_return"] for r in ours] == [r["safety_return"] for r in plain]


class _PrivateGain(experts.base.Expert):
    """A plugin's expert that keeps its setting in a private attribute (and declares its views
    per instance, which are no settings)."""

    def __init__(self, gain: float) -> None:
        self.domain, self.observation_shapes, self.action_shape, self._gain = "dubins_room", {"pose": (3,)}, (1,), gain

    def act(self, observations):
        return np.full((len(observations["pose"]), 1), np.tanh(self._gain))


def test_an_experts_private_setting_keeps_its_runs_apart(tmp_path: Path) -> None:
    assert _PrivateGain(1.0).identity() == {"expert": "_PrivateGain", "expert_class": f"{__name__}:_PrivateGain",
                                            "_gain": 1.0}
    dagger.run(TASK, _PrivateGain(1.0), rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)
    with pytest.raises(RunFolderError, match="another configuration"):
        dagger.run(TASK, _PrivateGain(5.0), rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)


class _Margin(rules.DropoutDAgger):
    """A rule subclass with a setting of its own that is no dataclass field."""

    def __init__(self, margin: float = 0.0, **params) -> None:
        super().__init__(**params)
        self.margin = margin

    def novice_acts(self, q):
        return super().novice_acts(q) & (q.rng.random(len(q.expert_action)) >= self.margin)


def test_a_rule_subclasss_own_attribute_keeps_its_runs_apart(tmp_path: Path, expert) -> None:
    spec = dagger.RunSpec(TASK, expert, _Margin(margin=1.0), TINY)
    assert spec.identity()["rule_attributes"] == {"margin": 1.0}
    dagger.run(TASK, expert, _Margin(margin=0.0), TINY, seed=0, out=tmp_path)
    with pytest.raises(RunFolderError, match="another configuration"):
        dagger.run(TASK, expert, _Margin(margin=1.0), TINY, seed=0, out=tmp_path)


class _Settings(experts.base.Expert):
    """A plugin's expert holding its settings as a plugin might: a dict, a 0-d tensor, a long array."""

    domain, observation_shapes, action_shape = "dubins_room", {"pose": (3,)}, (1,)

    def __init__(self, gain: float) -> None:
        import torch

        self.params, self.scale, self.table = {"gain": gain}, torch.tensor(gain), np.full(100, gain)

    def act(self, observations):
        return np.full((len(observations["pose"]), 1), np.tanh(self.params["gain"]))


def test_settings_in_dicts_tensors_and_long_arrays_are_read() -> None:
    one, five = _Settings(1.0).identity(), _Settings(5.0).identity()
    assert one["params"] == {"gain": 1.0} and one["scale"] == 1.0 and set(one["table"]) == {"shape", "sha256"}
    assert all(one[k] != five[k] for k in ("params", "scale", "table"))


def test_two_experts_of_one_name_in_two_modules_are_told_apart() -> None:
    other = type("_PrivateGain", (_PrivateGain,), {"__module__": "elsewhere"})
    assert other(1.0).identity() != _PrivateGain(1.0).identity()


def test_a_rule_subclasss_dict_attribute_keeps_its_runs_apart(expert) -> None:
    class Options(rules.DropoutDAgger):
        def __init__(self, options: dict) -> None:
            super().__init__()
            self.options = options

    identities = [dagger.RunSpec(TASK, expert, Options({"margin": m}), TINY).identity() for m in (0.0, 1.0)]
    assert identities[0]["rule_attributes"] == {"options": {"margin": 0.0}} and identities[0] != identities[1]


def test_a_rule_subclasss_private_setting_keeps_its_runs_apart_and_learned_state_does_not(expert) -> None:
    class Private(rules.DropoutDAgger):
        def __init__(self, margin: float) -> None:
            super().__init__()
            self._margin = margin

    class Thrifty(rules.ThriftyDAgger):  # a subclass of a rule with learned state of its own
        pass

    assert Private(0.5).attributes() == {"_margin": 0.5} and Private(0.5).attributes() != Private(1.0).attributes()
    assert Thrifty().attributes() == {}
    for rule_id in rules.available():
        assert rules.make_rule(rule_id).attributes() == {}, rule_id
    thrifty = rules.make_rule("thrifty_dagger")
    dagger.run(TASK, expert, thrifty, TINY, seed=0)  # learns, and keeps its scratch
    assert thrifty.attributes() == {}
