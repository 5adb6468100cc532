"""Parameters: Table 1 defaults, unique names, profiles and --param overrides."""

import re
from dataclasses import fields, replace

import pytest

from hclt_cli.device.estimate import NCNN_BAND
from hclt_cli.errors import ConfigError
from hclt_cli.params import (
    HCLTParams,
    QualityParams,
    SwitchingParams,
    at_frame_rate,
    builtin_profiles,
    describe,
    load_profile,
    param_values,
    parse_assignments,
)
from hclt_cli.runner import live_params


def test_names_are_unique_across_groups():
    names = [name for _, name, _, _, _ in describe()]
    assert len(names) == len(set(names))


def test_every_parameter_is_documented():
    missing = [f"{g}.{n}" for g, n, _, _, doc in describe() if not doc]
    assert missing == []


def test_table1_defaults():
    p = HCLTParams()
    assert (p.switching.tau_low, p.switching.tau_high) == (0.40, 0.65)
    assert (
        p.feedforward.m_max,
        p.feedforward.m_min,
        p.feedforward.lk_window,
        p.feedforward.eta,
    ) == (30, 5, 15, 0.15)
    assert (p.drift_guard.gamma, p.drift_guard.c_det_override) == (3.0, 0.3)


def test_overrides_by_short_and_dotted_name():
    p = HCLTParams().with_values(
        {"beta": "0.7", "switching.rd_share": "0.25", "use_feedforward": "off"}
    )
    assert (
        p.quality.beta == 0.7
        and p.switching.rd_share == 0.25
        and p.feedforward.use_feedforward is False
    )


@pytest.mark.parametrize(
    "bad",
    [
        {"nope": "1"},
        {"beta": "x"},
        {"n_bad": "2.5"},
        {"mode": "fast"},
        {"rd_share": "1.5"},
        {"quality.tau_low": "0.3"},
        {"narrow_checks": "true"},  # one of auto, on, off
    ],
)
def test_bad_overrides_are_config_errors(bad):
    with pytest.raises(ConfigError):
        HCLTParams().with_values(bad)


def test_builtin_profiles_load_and_differ():
    assert {"pc", "rk3588"} <= set(builtin_profiles())
    pc, rk = load_profile("pc").params(), load_profile("rk3588").params()
    assert pc.runtime.rd != rk.runtime.rd


def test_the_board_s_cpu_costs_are_the_pc_s_times_the_a76_factor():
    """The rk3588 profile estimates its CPU costs from the pc profile's (the FD, the loop's
    own work, decoding) times the middle of the A76 slowdown band; when the pc profile's
    change, the board's must follow, or its modelled schedule charges a loop that no
    longer exists."""
    board = load_profile("rk3588")
    pc, rk = load_profile("pc").costs, board.costs
    band = NCNN_BAND["A76"]
    factor = (band.low + band.high) / 2
    for name in (board.params().runtime.fd, "loop", "decode_per_megapixel"):
        assert rk[name] == pytest.approx(pc[name] * factor, rel=0.02), name


def test_live_input_aims_at_the_source_s_rate_unless_the_user_set_one():
    """A camera's rate replaces the profile's target rate (the profile's ``f_target`` is
    among the names it set); a rate the user set, or a source that does not say its rate,
    leaves it."""
    profile = load_profile("pc")
    params, explicit = profile.params(), frozenset(profile.overrides)
    assert "switching.f_target" in explicit
    assert live_params(params, explicit, frozenset(), 60.0).switching.f_target == 60.0
    assert live_params(params, explicit, frozenset({"f_target"}), 60.0).switching.f_target == 30.0
    assert live_params(params, explicit, frozenset(), None).switching.f_target == 30.0
    assert at_frame_rate({"beta": "0.7"}, 25.0) == {"beta": "0.7", "switching.f_target": "25"}
    assert at_frame_rate({}, 1e6) == {} and at_frame_rate({}, 0.0) == {}  # no rate a camera has


def test_user_profile_file(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('description = "x"\n[switching]\nf_target = 60\n[quality]\nbeta = 0.5\n')
    prof = load_profile(str(path))
    assert prof.name == "mine"
    p = prof.params()
    assert p.switching.f_target == 60.0 and p.quality.beta == 0.5


PER_RD = """
[runtime]
rd = "lightfc"
[switching]
schedule = "budget"
rd_budget = 0.25
[rd.nanotrack-v3.switching]
rd_budget = 0.4
"""


def test_a_profile_s_values_for_one_rd_come_with_that_rd_and_under_the_caller_s(tmp_path):
    path = tmp_path / "per_rd.toml"
    path.write_text(PER_RD)
    prof = load_profile(str(path))
    assert prof.params().switching.rd_budget == 0.25
    assert prof.params({"runtime.rd": "vittrack"}).switching.rd_budget == 0.25
    assert prof.params({"runtime.rd": "nanotrack-v3"}).switching.rd_budget == 0.4
    # the caller's value wins, by its dotted or its short name
    assert prof.params({"runtime.rd": "nanotrack-v3", "switching.rd_budget": 0.3}).switching.rd_budget == 0.3
    assert prof.params({"rd": "nanotrack-v3", "rd_budget": "0.2"}).switching.rd_budget == 0.2


def test_a_hybrid_by_name_gets_its_rd_s_profile_values(tmp_path):
    from hclt_cli.trackers import TrackerBuilder

    path = tmp_path / "per_rd.toml"
    path.write_text(PER_RD)
    builder = TrackerBuilder(None, str(path))
    assert builder.hybrid_params("hclt:nanotrack-v3").switching.rd_budget == 0.4
    assert builder.hybrid_params("hclt:vittrack").switching.rd_budget == 0.25
    assert builder.hybrid_params("hclt:nanotrack-v3[switching.rd_budget=0.2]").switching.rd_budget == 0.2
    assert TrackerBuilder(None, str(path), (("rd_budget", "0.3"),)).hybrid_params(
        "hclt:nanotrack-v3").switching.rd_budget == 0.3


@pytest.mark.parametrize(("text", "message"), [
    ("[rd.kcf.switching]\nrd_budget = 0.4\n", r"\[rd.kcf\]: not a reliable detector"),
    ("[rd.nosuch.switching]\nrd_budget = 0.4\n", r"\[rd.nosuch\]: not a reliable detector"),
    ("[rd.vittrack.runtime]\nintra_op_threads = 2\n", r"\[rd.vittrack.runtime\]: not a parameter group"),
    ("[rd.vittrack]\nrd_budget = 0.4\n", r"\[rd.vittrack\] must hold tables"),
    ("[rd.vittrack.switching]\nrd_budget = -1\n", "rd_budget"),
])
def test_bad_per_rd_tables_are_named(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_profile(str(path))


def test_bad_profiles(tmp_path):
    with pytest.raises(ConfigError, match="unknown profile"):
        load_profile("nosuch")
    bad = tmp_path / "bad.toml"
    bad.write_text("[nosection]\nx = 1\n")
    with pytest.raises(ConfigError, match="unknown section"):
        load_profile(str(bad))
    bad.write_text("[quality]\nbeta = 'high'\n")
    with pytest.raises(ConfigError, match="beta"):
        load_profile(str(bad))
    bad.write_text("not toml [")
    with pytest.raises(ConfigError, match="cannot read"):
        load_profile(str(bad))


def test_parse_assignments():
    assert parse_assignments(["a=1", " b = x "]) == {"a": "1", "b": "x"}
    with pytest.raises(ConfigError):
        parse_assignments(["novalue"])


def test_as_dict_round_trips():
    p = HCLTParams().with_values({"beta": "0.75"})
    d = p.as_dict()
    assert d["quality"]["beta"] == 0.75
    assert set(d) == {f.name for f in fields(HCLTParams)}


@pytest.mark.parametrize("values, message", [
    # the values hclt was attacked with: each once crashed deep in the loop or ran on silently
    ({"quality.theta_p": "0"}, "theta_p = 0 is out of range: need 0 < theta_p ≤ 1"),
    ({"quality.hist_bins": "0,0,0"}, "hist_bins must be three bin counts"),
    ({"hysteresis.theta_bad": "-0.5"}, "theta_bad = -0.5 is out of range"),
    ({"hysteresis.n_bad": "0"}, "n_bad = 0 is out of range"),
    ({"hysteresis.n_bad": str(10**20)}, "n_bad = 1e+20 is out of range"),
    ({"quality.rf_window": "0"}, "rf_window = 0 is out of range"),
    ({"runtime.intra_op_threads": "-1"}, "intra_op_threads = -1 is out of range"),
    ({"tau_low": "0.9", "tau_high": "0.1"}, "tau_low (0.9) must not exceed tau_high (0.1)"),
    ({"quality.beta": "2"}, "beta = 2 is out of range: need 0 ≤ beta < 1"),
    ({"quality.beta": "nan"}, "bad value 'nan' for parameter 'beta'"),
    ({"tau_low": "0.8", "tau_high": "0.9"}, None),  # both raised at once: checked together
    ({"m_min": "40"}, "m_min (40) must not exceed m_max (30)"),
])
def test_out_of_range_values_are_refused_by_name(values, message):
    if message is None:
        HCLTParams().with_values(values)
        return
    with pytest.raises(ConfigError) as err:
        HCLTParams().with_values(values)
    assert message in str(err.value)


def test_ranges_hold_for_the_library_api_and_profiles_too(tmp_path):
    from hclt_cli.params import QualityParams

    with pytest.raises(ConfigError, match="beta = 2"):
        QualityParams(beta=2.0)  # constructed in code, no --param parsing involved
    path = tmp_path / "mine.toml"
    path.write_text("[hysteresis]\nn_bad = 0\n")
    with pytest.raises(ConfigError, match="n_bad = 0 is out of range"):
        load_profile(str(path))


def test_every_default_is_in_its_range_and_every_number_has_one():
    HCLTParams()  # the defaults pass their own checks
    rows = describe()
    numeric = [(g, n) for g, n, default, _, _ in rows
               if isinstance(default, (int, float)) and not isinstance(default, bool)]
    unbounded = [f"{g}.{n}" for g, n, _, allowed, _ in rows if (g, n) in numeric and not allowed]
    assert numeric and unbounded == []


def test_profile_files_that_cannot_be_read_are_named(tmp_path):
    with pytest.raises(ConfigError, match="profile file .*missing.toml does not exist"):
        load_profile(str(tmp_path / "missing.toml"))
    latin = tmp_path / "latin.toml"
    latin.write_bytes('description = "caméra"\n'.encode("latin-1"))
    with pytest.raises(ConfigError, match="not UTF-8"):
        load_profile(str(latin))


def test_the_library_s_params_are_objects_taken_whole_or_names_value_by_value():
    pc = load_profile("pc").params()
    switching = SwitchingParams(rd_budget=0.5)
    own = pc.with_values(param_values(switching))
    assert own.switching == switching and own.switching.schedule == "economy" != pc.switching.schedule
    assert own.quality == pc.quality and own.runtime == pc.runtime
    by_name = pc.with_values(param_values({"rd_budget": 0.5}))
    assert by_name.switching == replace(pc.switching, rd_budget=0.5)
    whole = HCLTParams(quality=QualityParams(beta=0.7))
    assert pc.with_values(param_values(whole)) == whole
    # a list: later parts over earlier, typed values kept as they are (a tuple, not its text)
    values = param_values([whole, switching, {"beta": 0.5, "quality.hist_bins": (4, 4, 4)}])
    assert values["quality.beta"] == 0.5 and values["quality.hist_bins"] == (4, 4, 4)
    assert values["switching.rd_budget"] == 0.5 and param_values(None) == {}


@pytest.mark.parametrize(("params", "message"), [
    ("beta=0.7", "params take HCLTParams, a parameter group such as SwitchingParams, a mapping of name to value, "
                 "or a list of these; got str"),
    ([SwitchingParams(), 3], "got int"),
    ({1: 0.5}, "a parameter name is text such as 'quality.beta', got 1"),
    ({"no_such": 1}, "unknown parameter 'no_such'"),
])
def test_params_of_another_kind_are_one_line_errors(params, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        param_values(params)


def test_runs_that_must_be_reproducible_search_inline_unless_told_otherwise():
    from hclt_cli.params import search_inline

    assert search_inline({"beta": "0.7"}) == {"beta": "0.7", "recovery.worker": "inline"}
    assert search_inline({"worker": "thread"}) == {"worker": "thread"}
    assert search_inline({"recovery.worker": "thread"}) == {"recovery.worker": "thread"}
