"""The versioned identity: every schema migrates to the current one through `identity.migrate`,
older run folders resume (and are recorded in the current schema from then on), names keep the
hashes they had, and a newer schema is refused with one line."""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path

import pytest
import torch

from dropdagger import experts, rules
from dropdagger.loop import dagger, identity
from dropdagger.loop.dagger import DaggerConfig
from dropdagger.novice import NoviceConfig
from dropdagger.loop.runs import RunFolderError

TASK = "dubins_room/exit_discrete"
TINY = DaggerConfig(epochs=2, episodes=2, eval_episodes=2, novice=NoviceConfig(train_epochs=1, hidden=(8,)),
                    task_kwargs={"levels": 3})


def schema_one(ident: dict) -> dict:
    """What a version before the schema recorded for `ident`: the settings added since left out at
    the values of then, no class for a registered rule, and the loss as given."""
    old = identity.name_form(ident)
    old["config"]["novice"]["loss"] = "mse"
    return old


@pytest.fixture(scope="module")
def expert():
    from dropdagger import tasks

    return experts.load("dubins_room_discrete", env=tasks.load("dubins_room", "exit_discrete", {"levels": 3}))


def _metrics(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if not k.startswith("time_")} for r in rows]


def test_a_schema_one_identity_migrates_to_the_current_one(expert) -> None:
    spec = dagger.RunSpec(TASK, expert, rules.DropoutDAgger(), TINY)
    current = spec.identity(100, discrete=True)
    assert current["schema"] == identity.SCHEMA and current["config"]["novice"]["loss"] == "cross_entropy"
    assert current["rule_params"]["norm"] == "l2" and current["config"]["novice"]["dropout_inputs"] is True
    old = schema_one(current)
    assert "schema" not in old and "rule_class" not in old and "norm" not in old["rule_params"]
    assert "rule_attributes" not in old and current["rule_attributes"] == {}
    assert identity.migrate(old, current) == current
    assert identity.migrate(current, current) == current  # the current schema is left as it is
    other = dict(old, task="dubins_room/exit")  # the loss is read from the current run only on the same task
    assert identity.migrate(other, current)["config"]["novice"]["loss"] == "mse"


def test_an_older_folder_resumes_through_the_migration(tmp_path: Path, expert, monkeypatch) -> None:
    """A folder written in schema 1 (its config.json and both checkpoint stamps) resumes to the
    table an uninterrupted run gives, and records the current schema from then on."""
    save = dagger._Run.save

    def save_then_stop(run) -> None:
        save(run)
        raise KeyboardInterrupt  # stopped after its first epoch's checkpoint

    folder = tmp_path / "old"
    with monkeypatch.context() as patch:
        patch.setattr(dagger._Run, "save", save_then_stop)
        with pytest.raises(KeyboardInterrupt):
            dagger.run(TASK, expert, rules.DropoutDAgger(), TINY, seed=0, out=folder)
    config = json.loads((folder / "config.json").read_text())
    current = {k: v for k, v in config.items() if k not in ("version", "run_hash")}
    old = schema_one(current)
    (folder / "config.json").write_text(json.dumps({**old, "version": "0.5.0"}))
    state = torch.load(folder / "checkpoint.pt", weights_only=True)
    buffer = io.BytesIO()
    torch.save({**state, "identity": old}, buffer)
    (folder / "checkpoint.pt").write_bytes(buffer.getvalue())
    sidecar = {"sha256": hashlib.sha256(buffer.getvalue()).hexdigest(), "replaces": None, "identity": old}
    (folder / "checkpoint.sha256").write_text(json.dumps(sidecar))

    resumed = dagger.run(TASK, expert, rules.DropoutDAgger(), TINY, seed=0, out=folder)
    whole = dagger.run(TASK, expert, rules.DropoutDAgger(), TINY, seed=0, out=tmp_path / "whole")
    assert _metrics(resumed) == _metrics(whole) and len(resumed) == 2
    rewritten = json.loads((folder / "config.json").read_text())
    assert rewritten["schema"] == identity.SCHEMA and rewritten["version"] == "0.5.0"
    assert {k: v for k, v in rewritten.items() if k != "version"} == \
        {k: v for k, v in json.loads((tmp_path / "whole" / "config.json").read_text()).items() if k != "version"}
    assert len(dagger.load_run(folder)["records"]) == 2


def test_a_newer_schema_is_refused_with_one_line(tmp_path: Path, expert) -> None:
    dagger.run(TASK, expert, rules.BehaviorCloning(), dataclasses_replace(TINY, epochs=1), seed=0, out=tmp_path)
    config = json.loads((tmp_path / "config.json").read_text())
    (tmp_path / "config.json").write_text(json.dumps({**config, "schema": identity.SCHEMA + 1}))
    with pytest.raises(RunFolderError, match=r"config\.json: written in identity schema 3 by a newer dropdagger"):
        dagger.run(TASK, expert, rules.BehaviorCloning(), TINY, seed=0, out=tmp_path)


def dataclasses_replace(config: DaggerConfig, **changes) -> DaggerConfig:
    import dataclasses

    return dataclasses.replace(config, **changes)


def test_a_plugin_experts_schema_one_identity_reads_its_class_from_the_current_one() -> None:
    current = {"schema": 2, "task": "t", "expert": {"expert": "Mine", "expert_class": "lab:Mine", "gain": 1.0}}
    assert identity.migrate({"task": "t", "expert": {"expert": "Mine", "gain": 1.0}}, current)["expert"] == \
        current["expert"]
    assert "expert_class" not in identity.migrate({"task": "t", "expert": {"expert": "Mine", "gain": 2.0}},
                                                  current)["expert"]
