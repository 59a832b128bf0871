"""The one bar of a command: a group's bar reports what runs (run, epoch, phase, episodes done)
and its epochs to the command's board, in this process or from a worker, and the board counts
a resumed run's finished epochs as done without crediting them to the rate."""

from __future__ import annotations

from pathlib import Path

from dropdagger.util import progress


def test_a_group_reports_its_runs_epochs_and_episodes_to_the_sink(tmp_path: Path) -> None:
    from dropdagger import experiments
    from dropdagger.presets import resolve, single_run, sized

    preset = sized(single_run("dubins_room/exit", "behavior_cloning", {}), True,
                   settings={"dagger": {"epochs": 2, "episodes": 2, "eval_episodes": 2}, "novice": {"train_epochs": 1}})
    messages: list[tuple] = []
    experiments.run_unit(resolve(preset, [0]), str(tmp_path), progress=messages.append)
    assert messages[0] == ("start", 2, 0) and messages[-1] == ("close",)
    assert sum(m[1] for m in messages if m[0] == "epochs") == 2
    statuses = [m[1] for m in messages if m[0] == "status"]
    assert any(s.startswith("behavior_cloning") and "epoch 1: combined 2/2" in s for s in statuses), statuses
    assert any("novice-alone 2/2" in s for s in statuses) and any("training 1 novice" in s for s in statuses)

    again: list[tuple] = []  # resumed: every epoch is done
    experiments.run_unit(resolve(preset, [0]), str(tmp_path), progress=again.append)
    assert again == [("start", 2, 2), ("close",)]


def test_the_board_shows_each_group_and_counts_resumed_epochs_as_done(capsys) -> None:
    board = progress.Board(total=5, groups=2, enabled=True)
    board.receive(0, ("start", 3, 2))  # a resumed run: 2 of its 3 epochs done
    board.receive(1, ("start", 2, 0))
    board.receive(0, ("status", "dropout_dagger epoch 2: combined 3/5"))
    board.receive(1, ("status", "vanilla_dagger epoch 0: novice-alone 1/5"))
    assert board.tqdm.n == 2 and board.tqdm.initial == 2  # done, but not towards the rate
    assert board.tqdm.postfix == ("[1/2] dropout_dagger epoch 2: combined 3/5; "
                                  "[2/2] vanilla_dagger epoch 0: novice-alone 1/5")
    board.receive(0, ("epochs", 1))
    board.receive(0, ("close",))
    assert board.tqdm.n == 3 and board.tqdm.postfix == "[2/2] vanilla_dagger epoch 0: novice-alone 1/5"
    board.receive(1, ("close",))
    assert board.tqdm.postfix == "2/2 groups done"
    board.close()
    assert capsys.readouterr().err.count("\n") == 1  # one bar, ended once


def test_a_bar_reports_to_the_sink_only_within_reporting_to() -> None:
    sent: list[tuple] = []
    with progress.reporting_to(sent.append):
        bar = progress.bar(4, 1)
        bar.set_postfix_str("x")
        bar.update(1)
        bar.close()
        assert type(progress.bar(4, disable=True)).__name__ != "_Forwarded"  # a quiet bar reports nothing
    assert sent == [("start", 4, 1), ("status", "x"), ("epochs", 1), ("close",)]
    alone = progress.bar(2, disable=True)
    assert hasattr(alone, "format_dict")  # outside: a tqdm bar of its own
    alone.close()


def test_close_all_leaves_no_bar_open() -> None:
    from tqdm import tqdm

    left = tqdm(total=3, disable=False, leave=False)
    progress.close_all()
    assert left not in getattr(tqdm, "_instances", set())
