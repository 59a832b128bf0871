"""One task factory signature everywhere: the loop calls a factory as ``factory(random=seed)``
(a "module:factory" task also with its task parameters as keywords), as dm_control's SUITE
factories are called, so a SUITE's own factory is a task as it stands; a factory that cannot
be called so, raises, or gives no environment is refused in one line naming it."""

from __future__ import annotations

import dm_env
import pytest

from dropdagger import tasks
from dropdagger.loop import environments, rollout
from dropdagger.tasks import dubins_room


def test_a_suite_factory_is_a_task_as_it_stands() -> None:
    factory = environments.env_factory(dubins_room.SUITE["exit"])
    batch = rollout.EnvBatch(factory, 2)
    assert all(isinstance(env, dm_env.Environment) for env in batch.envs)
    first = batch.reset(0, 7).observation["lidar"]
    again = tasks.load("dubins_room", "exit", task_kwargs={"random": 7}).reset().observation["lidar"]
    assert (first == again).all()  # the seed reaches the task as `random`


def test_every_factory_the_loop_gives_takes_random() -> None:
    for factory in (environments.env_factory("dubins_room/exit"),
                    environments.env_factory(lambda random: tasks.load("dubins_room", "exit",
                                                                       task_kwargs={"random": random}))):
        assert isinstance(factory(random=3), dm_env.Environment)


def test_a_factory_taking_the_seed_otherwise_is_refused_by_name() -> None:
    def by_seed(seed):
        return tasks.load("dubins_room", "exit", task_kwargs={"random": seed})

    with pytest.raises(ValueError, match=r"task factory 'test_a_factory.*by_seed' cannot be called as "
                                         r"factory\(random=seed\).*keyword `random`"):
        environments.env_factory(by_seed)


def test_a_module_factory_that_raises_or_gives_no_environment_is_named(tmp_path, monkeypatch) -> None:
    (tmp_path / "some_tasks.py").write_text("def raises(random, size=1):\n    raise RuntimeError('no room')\n"
                                            "def nothing(random):\n    return None\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(ValueError, match=r"^task 'some_tasks:raises': calling factory\(random=0, \*\*task_kwargs\) "
                                         r"raised RuntimeError: no room$"):
        environments.env_factory("some_tasks:raises", {"size": 2})
    with pytest.raises(ValueError, match=r"^task 'some_tasks:nothing' is not a task factory: called with random=0 it "
                                         r"gave None, not a dm_env.Environment$"):
        environments.env_factory("some_tasks:nothing")
    with pytest.raises(ValueError, match=r"cannot be called as factory\(random=seed, \*\*task_kwargs\)"):
        environments.env_factory("some_tasks:nothing", {"size": 2})
