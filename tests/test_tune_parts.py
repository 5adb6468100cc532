"""``hclt tune``'s parts that need no cluster: the search space, the objective, the best
trial, the Pareto front and the profile it writes."""

from __future__ import annotations

import re

import pytest

from hclt_cli.errors import ConfigError
from hclt_cli.params import HCLTParams, load_profile
from hclt_cli.tune.objective import TrialScores, objective, parse_weights
from hclt_cli.tune.outputs import best_trial, pareto_front, write_profile
from hclt_cli.tune.search import trial_tracker
from hclt_cli.tune.space import SearchSpace, load_space, parse_grid, parse_range


def test_grids_and_ranges_parse_and_are_checked_against_the_parameters(tmp_path):
    assert parse_grid("agree_iou=0.7,0.8") == ("agree_iou", [0.7, 0.8])
    assert parse_range("max_fd_run=2:20") == ("max_fd_run", (2, 20))
    space = SearchSpace(dict([parse_grid("agree_iou=0.7,0.8")]), dict([parse_range("beta=0.6:0.9")])).qualified()
    assert space.names == ["switching.agree_iou", "quality.beta"]
    space.check(HCLTParams())
    with pytest.raises(ConfigError, match="unknown parameter 'nosuch'"):
        SearchSpace({"nosuch": [1]}).qualified()
    with pytest.raises(ConfigError):  # outside the parameter's own range
        SearchSpace({"switching.agree_iou": [0.5, 1.5]}).check(HCLTParams())
    with pytest.raises(ConfigError, match="must be below"):
        SearchSpace(ranges={"quality.beta": (0.9, 0.5)}).check(HCLTParams())
    with pytest.raises(ConfigError, match="NAME=LOW:HIGH"):
        parse_range("beta=0.5")
    path = tmp_path / "space.toml"
    path.write_text('[grid]\n"switching.agree_iou" = [0.7, 0.9]\n[range]\n"quality.beta" = [0.6, 0.9]\n')
    assert load_space(path) == SearchSpace({"switching.agree_iou": [0.7, 0.9]}, {"quality.beta": (0.6, 0.9)})
    path.write_text("[grids]\n")
    with pytest.raises(ConfigError, match="unknown table"):
        load_space(path)


@pytest.mark.parametrize("text, message", [
    ("grid = 5", "grid must be a table [grid]"),
    ("grid = [1, 2]", "grid must be a table [grid]"),
    ('range = "x"', "range must be a table [range]"),
    ('[grid]\n"quality.hist_bins" = [[8, 8, 4], [4, 4, 4]]', "grid quality.hist_bins: [8, 8, 4] is not a number"),
    ('[range]\n"quality.beta" = [true, 0.9]', "range quality.beta must be [low, high]"),
])
def test_a_space_file_of_the_wrong_shape_is_one_line_naming_the_key(text, message, tmp_path):
    path = tmp_path / "space.toml"
    path.write_text(text + "\n")
    with pytest.raises(ConfigError, match=re.escape(message)) as err:
        load_space(path)
    assert "\n" not in str(err.value)


def test_the_objective_and_its_weights():
    scores = TrialScores(auc=0.7, lt_f=0.6, fps=100.0)
    assert objective(scores, "auc", {}) == 0.7 and objective(scores, "fps", {}) == 100.0
    assert objective(scores, "mix", parse_weights("auc=1,fps=0.002")) == pytest.approx(0.9)
    with pytest.raises(ConfigError, match="needs --weights"):
        objective(scores, "mix", {})
    with pytest.raises(ConfigError, match="expected auc=W"):
        parse_weights("speed=1")
    for bad, message in (("auc=-1", "0 or more"), ("fps=nan", "0 or more"), ("auc=inf", "0 or more"),
                         ("auc=0,fps=0", "at least one weight must be above 0")):
        with pytest.raises(ConfigError, match=message):
            parse_weights(bad)


def test_the_best_trial_is_the_first_of_equals_and_the_front_is_undominated():
    rows = [{"params": {"a": 1}, "objective": 0.7, "auc": 0.7, "fps": 90.0},
            {"params": {"a": 2}, "objective": 0.7, "auc": 0.7, "fps": 120.0},
            {"params": {"a": 3}, "objective": 0.6, "auc": 0.6, "fps": 200.0},
            {"params": {"a": 4}, "objective": 0.5, "auc": 0.5, "fps": 150.0}]
    assert best_trial(rows)["params"] == {"a": 1}  # not the faster one: FPS is measured
    assert [r["params"]["a"] for r in pareto_front(rows)] == [2, 3]


def test_the_best_profile_loads_and_carries_the_base_and_the_trial(tmp_path):
    base = load_profile("pc")
    path = write_profile(base, "vittrack", {"switching.agree_iou": 0.9, "switching.max_fd_run": 5},
                         tmp_path / "best.toml", 'a "quoted" note')
    best = load_profile(str(path))
    params = best.params()
    assert params.runtime.rd == "vittrack" and params.switching.agree_iou == 0.9
    assert params.switching.max_fd_run == 5 and best.costs == base.costs
    assert best.description == 'a "quoted" note'
    assert trial_tracker("vittrack", {"b": 2, "a": 1}) == "hclt:vittrack[a=1,b=2]"
