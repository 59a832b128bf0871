"""Presets, sweeps (serial, processes, Dask), the results table and the figures."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from dropdagger import experiments  # noqa: F401
from dropdagger.util.tables import RESULT_COLUMNS
from dropdagger.experiments import apply_overrides, load_preset, plan_units, reproduce, resolve, shrink

SMALL = ["dagger.epochs=2", "dagger.episodes=2", "dagger.eval_episodes=2", "novice.train_steps=20"]


def test_presets_resolve_to_the_papers_settings() -> None:
    fig3 = resolve(load_preset("fig3"), [0, 1, 2])
    assert len(fig3) == 15 and {e.rule for e in fig3} == {
        "dropout_dagger", "vanilla_dagger", "safe_dagger_star", "behavior_cloning", "expert_labels_only"}
    dropout = next(e for e in fig3 if e.rule == "dropout_dagger")
    assert dropout.rule_params == {"tau": 0.3, "p": 0.6, "n": 50, "acts_with": "mean"}
    assert dropout.config["novice"]["dropout"] == 0.05 and dropout.config["novice"]["train_steps"] == 100
    assert dropout.config["novice"]["warm_start"] is True and dropout.config["novice"]["batch_size"] == 32
    assert dropout.config["epochs"] == 10 and dropout.config["episodes"] == 50
    fig6 = resolve(load_preset("fig6"), [0])
    settings = {(e.rule_params["tau"], e.rule_params["p"], e.config["novice"]["dropout"]) for e in fig6}
    assert len(settings) == 10 and (0.6, 0.6, 0.1) in settings
    assert load_preset("fig4")["task_kwargs"] == {"frame_skip": 5, "novice_noise": 0.1}


def test_fig5_and_fig6_share_their_common_run() -> None:
    entries = resolve(load_preset("fig5"), [0]) + resolve(load_preset("fig6"), [0])
    units = plan_units(entries, workers=1)
    assert sum(len(u) for u in units) == 14  # 5 + 10 settings, one in common


def test_units_split_for_workers() -> None:
    entries = resolve(load_preset("fig5"), [0])
    units = plan_units(entries, workers=2)
    assert len(units) == 2 and sorted(len(u) for u in units) == [2, 3]
    # Three seeds: each half holds runs of every rule, not the first rules' seeds.
    units = plan_units(resolve(load_preset("fig5"), [0, 1, 2]), workers=2)
    assert [len({e.rule for e in u}) for u in units] == [5, 5]


def test_quick_shrinks_and_overrides_apply() -> None:
    quick = resolve(load_preset("fig5"), [0], quick=True)[0]
    assert quick.config["epochs"] == 4 and quick.config["episodes"] == 8 and quick.config["novice"]["train_steps"] == 100
    preset = apply_overrides(load_preset("fig5"), ["task_kwargs.sigma_2=10.0", "dagger.epochs=4"])
    entry = resolve(preset, [0])[0]
    assert entry.task_kwargs["sigma_2"] == 10.0 and entry.config["epochs"] == 4
    assert entry.config_hash() != resolve(load_preset("fig5"), [0])[0].config_hash()
    # An explicit setting wins over --quick's shrinking (reproduce applies --set after it).
    shrunk = resolve(apply_overrides(shrink(load_preset("fig5")), ["dagger.epochs=7"]), [0])[0]
    assert shrunk.config["epochs"] == 7 and shrunk.config["episodes"] == 8
    # "section.key=" removes a preset's setting, so the library's default applies.
    literal = resolve(apply_overrides(load_preset("fig3"), ["novice.train_steps=", "novice.warm_start=false"]), [0])[0]
    assert literal.config["novice"]["train_steps"] is None and literal.config["novice"]["train_epochs"] == 100
    with pytest.raises(ValueError, match="nosection"):
        apply_overrides(load_preset("fig3"), ["nosection.key="])
    # Settings apply in the order given, clearing included.
    assert apply_overrides(load_preset("fig3"), ["novice.train_steps=", "novice.train_steps=7"])["novice"]["train_steps"] == 7
    assert "train_steps" not in apply_overrides(load_preset("fig3"), ["novice.train_steps=7", "novice.train_steps="])["novice"]


@pytest.mark.parametrize("override, match", [
    ("dagger.epochs=0", "epochs"),
    ("task_kwargs.sigma_1=-1.0", "sigma_1"),
    ("novice.dropout=1.2", "dropout"),
    ("nosection.x=1", "no section"),
    ("epochs", "key=value"),
    ("dagger.foo=1", r"unknown DAgger settings \['foo'\]"),
    ("novice.foo=1", r"unknown novice settings \['foo'\]"),
    ("foo=1", "unknown setting"),
    ('panels=["safety", "foo"]', r"unknown panel names \['foo'\]; valid: \['safety', 'learning'"),
])
def test_bad_settings_are_refused_before_any_work(override: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        resolve(apply_overrides(load_preset("fig5"), [override]), [0])


def test_unknown_figure_lists_the_valid_ones() -> None:
    with pytest.raises(ValueError, match="fig3"):
        load_preset("fig7")


def test_bad_rule_in_a_preset(tmp_path: Path) -> None:
    preset = load_preset("fig5")
    preset["runs"] = [{"rule": "dropout_dagger", "tau": -1.0}]
    with pytest.raises(ValueError, match="tau"):
        resolve(preset, [0])
    preset["runs"] = [{"rule": "magic"}]
    with pytest.raises(ValueError, match="valid rules"):
        resolve(preset, [0])


def test_a_preset_listing_one_run_twice_is_refused_before_any_work() -> None:
    preset = load_preset("fig5")
    preset["runs"] = [{"rule": "behavior_cloning"}, {"rule": "dropout_dagger"}, {"rule": "dropout_dagger", "tau": 0.3}]
    with pytest.raises(ValueError, match=r"\[\[runs\]\] entries 2 and 3 are the same run \(dropout_dagger_"):
        resolve(preset, [0, 1])  # tau 0.3 is the default: the third entry is the second
    preset["runs"][2]["tau"] = 0.4
    assert len(resolve(preset, [0, 1])) == 6


def _table(path: Path) -> list[dict]:
    with path.open() as f:
        return [{k: v for k, v in row.items() if not k.startswith("time_") and k not in ("unit_seconds", "train_group_size")}
                for row in csv.DictReader(f)]


def test_reproduce_writes_the_tidy_table_and_figures(tmp_path: Path) -> None:
    table = reproduce(["fig5"], [0, 1], tmp_path, overrides=SMALL, progress=False)
    rows = _table(table)
    assert len(rows) == 5 * 2 * 2
    assert set(RESULT_COLUMNS) <= set(rows[0])
    assert {r["figure"] for r in rows} == {"fig5"}
    assert (tmp_path / "figures" / "fig5.png").stat().st_size > 10_000
    assert (tmp_path / "figures" / "fig5.pdf").exists()
    for path in (tmp_path / "runs").rglob("config.json"):  # each folder named by the hash its config records
        config = json.loads(path.read_text())
        assert "version" in config and config["seed"] == int(path.parent.name.removeprefix("seed"))
        assert path.parent.parent.name.endswith("-" + config["run_hash"][:10])
    # A finished run is not recomputed: the second call only reads checkpoints.
    before = {p: p.stat().st_mtime_ns for p in (tmp_path / "runs").rglob("checkpoint.pt")}
    reproduce(["fig5"], [0, 1], tmp_path, overrides=SMALL, progress=False)
    assert before == {p: p.stat().st_mtime_ns for p in (tmp_path / "runs").rglob("checkpoint.pt")}


def test_dask_cluster_gives_the_serial_results(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    serial = _table(reproduce(["fig5"], [0], tmp_path / "serial", overrides=SMALL, progress=False, plot=False))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with distributed.Client(cluster) as client:
            dask = _table(reproduce(["fig5"], [0], tmp_path / "dask", overrides=SMALL, progress=False, plot=False,
                                    scheduler=cluster.scheduler_address))
            assert client.scheduler_info()["workers"]
    key = lambda r: (r["setting"], r["seed"], r["epoch"])  # noqa: E731
    assert sorted(serial, key=key) == sorted(dask, key=key)


def test_local_processes_give_the_serial_results(tmp_path: Path) -> None:
    overrides = SMALL + ["dagger.epochs=1"]
    serial = _table(reproduce(["fig5"], [0], tmp_path / "serial", overrides=overrides, progress=False, plot=False))
    parallel = _table(reproduce(["fig5"], [0], tmp_path / "procs", overrides=overrides, progress=False, plot=False,
                                workers=2))
    key = lambda r: (r["setting"], r["seed"], r["epoch"])  # noqa: E731
    assert sorted(serial, key=key) == sorted(parallel, key=key)


def test_a_malformed_preset_names_its_file(tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("figure = \n")
    with pytest.raises(ValueError, match="bad.toml is not valid TOML"):
        load_preset(str(bad))


def test_a_run_leaves_the_callers_torch_threads_as_they_were(tmp_path) -> None:
    import torch

    from dropdagger import experiments
    from dropdagger.util.threads import torch_threads

    small = ["dagger.epochs=1", "dagger.episodes=1", "dagger.eval_episodes=1", "novice.train_steps=5"]
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        experiments.reproduce(["fig5"], [0], tmp_path, overrides=small, progress=False, plot=False, threads=1)
        assert torch.get_num_threads() == 2
        with torch_threads(1):
            assert torch.get_num_threads() == 1
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


@pytest.mark.parametrize("preset, table", [("fig3", "paper"), ("fig5", "paper"), ("fig6", "paper"),
                                           ("tradeoff_dubins", "tradeoff_dubins"),
                                           ("tradeoff_cheetah_hidden", "tradeoff_cheetah_hidden")])
def test_committed_tables_keep_the_names_their_presets_give(preset: str, table: str) -> None:
    """A setting added to the configs at its default leaves every run's key (folder and table
    line) as it was: the committed tables' lines are the ones their presets resolve to now."""
    path = Path(__file__).resolve().parent.parent / "docs" / "results" / table / "results.csv"
    with open(path, newline="") as handle:
        committed = {row["setting"] for row in csv.DictReader(handle) if row["figure"] == preset}
    assert {e.key() for e in resolve(load_preset(preset), [0])} == committed


def test_a_later_novice_setting_at_its_default_is_left_out_of_names_only() -> None:
    from dropdagger.loop.dagger import DaggerConfig
    from dropdagger.loop.identity import name_form
    from dropdagger.novice import NoviceConfig

    plain = DaggerConfig().to_dict()
    assert plain["novice"]["dropout_inputs"] is None and plain["novice"]["output_bound"] is None  # every setting
    named = name_form({"config": plain})["config"]
    assert "dropout_inputs" not in named["novice"] and "output_bound" not in named["novice"]
    hidden = DaggerConfig(novice=NoviceConfig(dropout_inputs=False, output_bound=2.0)).to_dict()
    assert name_form({"config": hidden})["config"] == hidden
    assert DaggerConfig.from_dict(plain) == DaggerConfig() == DaggerConfig.from_dict(named)
    assert DaggerConfig.from_dict(hidden).novice.output_bound == 2.0
    whole = DaggerConfig(novice=NoviceConfig(dropout_inputs=True)).to_dict()  # the value runs had before the option
    assert name_form({"config": whole}) == name_form({"config": plain})
