"""Tests for hil.core.configuration / hil.core.config: strict TOML loading, base chains, presets, messages."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from hil.core.config import DEFAULT_CONFIG, Config, ConfigError

from hil.sim.config import SimConfig, load_config
from hil.core.configuration import build, deep_merge
from supervisor.controllers import HeadingSmcParams, SurgeSmcParams
from supervisor.supervisor import rough_water_profile


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def load_error(path: Path) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load_config(path)
    return info.value


# ------------------------------------------------------------------------- the defaults
def test_shipped_default_config_loads():
    cfg = load_config(DEFAULT_CONFIG)
    assert isinstance(cfg, Config)
    assert cfg.loop.rate_hz == 100.0
    assert cfg.supervisor.heading.output_max == 120.0
    assert cfg.supervisor.surge.output_offset == 10.0
    assert cfg.observers.smo.measurement_policy == "new"
    assert cfg.observers.smo.nominal_model == "coordinated_turn"
    assert cfg.supervisor.initial_heading_speed_mps == 3.0  # the file overrides the dataclass default 2.5


# configs/observers/ holds observer presets, not configs
SHIPPED_CONFIGS = sorted(p for pattern in ("*.toml", "controllers/*.toml") for p in DEFAULT_CONFIG.parent.glob(pattern))


@pytest.mark.parametrize("path", SHIPPED_CONFIGS, ids=lambda p: p.name)
def test_every_shipped_config_loads(path: Path) -> None:
    assert isinstance(load_config(path), SimConfig)


def test_rough_water_config_only_puts_the_profile_on_from_the_start():
    rough = load_config(DEFAULT_CONFIG.parent / "controllers" / "rough_water.toml")
    default = load_config(DEFAULT_CONFIG)
    assert default.supervisor.rough_water.detect == "auto" and rough.supervisor.rough_water.detect == "always"
    same = dataclasses.replace(rough.supervisor.rough_water, detect="auto")
    assert dataclasses.replace(rough.supervisor, rough_water=same) == default.supervisor
    assert dataclasses.replace(rough, supervisor=default.supervisor) == default
    profile = rough_water_profile(rough.supervisor)
    assert profile.heading == dataclasses.replace(default.supervisor.heading, lambda_h=0.45)
    assert profile.guidance == dataclasses.replace(default.supervisor.guidance, turn_radius_margin=2.0)


def test_load_config_without_a_path_reads_the_shipped_default():
    assert load_config() == load_config(DEFAULT_CONFIG)


def test_default_config_smo_gains_match_its_comment():
    # "[observers.smo.xy] K_1 = 1.4 m/s, K_4 = 2.0 m/s^2" (Eqs. 4-24, 4-28)
    xy = load_config().observers.smo.xy
    assert xy.k_position == pytest.approx(1.4)
    assert xy.k_rate == pytest.approx(2.0)


def test_empty_file_gives_the_schema_defaults(tmp_path):
    cfg = load_config(write(tmp_path / "empty.toml", ""))
    assert cfg == SimConfig()


# -------------------------------------------------------------------------------- errors
def test_missing_file(tmp_path):
    p = tmp_path / "nope.toml"
    err = load_error(p)
    assert str(err) == f"{p}: file not found"


def test_invalid_toml(tmp_path):
    p = write(tmp_path / "bad.toml", "[loop]\nrate_hz = = 3\n")
    err = load_error(p)
    assert str(err).startswith(f"{p}: not valid TOML: ")
    assert "line 2" in str(err)


def test_not_utf8(tmp_path):
    p = tmp_path / "bin.toml"
    p.write_bytes(b"\xff\xfe\x00rate")
    assert str(load_error(p)) == f"{p}: the file is not UTF-8 text"


def test_unknown_key_names_the_dotted_key_and_lists_known_keys(tmp_path):
    p = write(tmp_path / "c.toml", "[supervisor.heading]\nlamda_h = 0.5\n")
    err = load_error(p)
    assert err.where == "supervisor.heading.lamda_h"
    assert str(err).startswith(f"{p}: supervisor.heading.lamda_h: unknown key (known keys: ")
    known = [f.name for f in dataclasses.fields(HeadingSmcParams)]
    assert f"known keys: {', '.join(sorted(known))})" in str(err)
    assert "lambda_h" in str(err)


def test_unknown_top_level_table(tmp_path):
    err = load_error(write(tmp_path / "c.toml", "[controller]\nx = 1\n"))
    assert err.where == "controller"
    assert "known keys: disturbances, drivers, loop, observers, ports, scenario, sim, supervisor" in str(err)


def test_wrong_type_expected_a_number(tmp_path):
    p = write(tmp_path / "c.toml", '[observers.smo.xy]\nphi = "abc"\n')
    assert str(load_error(p)) == f'{p}: observers.smo.xy.phi: expected a number, got a string "abc"'


def test_bool_is_not_a_number(tmp_path):
    err = load_error(write(tmp_path / "c.toml", "[loop]\nrate_hz = true\n"))
    assert err.message == "expected a number, got a boolean true"


def test_integer_is_accepted_for_a_number_and_becomes_float(tmp_path):
    cfg = load_config(write(tmp_path / "c.toml", "[loop]\nrate_hz = 50\n"))
    assert cfg.loop.rate_hz == 50.0
    assert isinstance(cfg.loop.rate_hz, float)


def test_float_is_not_an_integer(tmp_path):
    err = load_error(write(tmp_path / "c.toml", "[observers.smo]\nsubsteps = 2.0\n"))
    assert (err.where, err.message) == ("observers.smo.substeps", "expected an integer, got a float 2.0")


def test_wrong_type_for_bool_and_string(tmp_path):
    err = load_error(write(tmp_path / "a.toml", "[supervisor.heading]\nintegral_surface = 1\n"))
    assert err.message == "expected true or false, got an integer 1"
    err = load_error(write(tmp_path / "b.toml", "[drivers]\ndbc = 3\n"))
    assert err.message == "expected a string, got an integer 3"


def test_scalar_where_a_table_is_expected(tmp_path):
    err = load_error(write(tmp_path / "c.toml", "loop = 5\n"))
    assert (err.where, err.message) == ("loop", "expected a table, got an integer 5")


def test_literal_choice(tmp_path):
    err = load_error(write(tmp_path / "c.toml", '[observers.smo]\nmeasurement_policy = "sometimes"\n'))
    assert err.where == "observers.smo.measurement_policy"
    assert err.message == 'expected one of "hold", "new", "predict", got a string "sometimes"'


def test_out_of_range_number(tmp_path):
    p = write(tmp_path / "c.toml", "[supervisor.heading]\nlambda_h = -1.0\n")
    assert str(load_error(p)) == f"{p}: supervisor.heading.lambda_h: -1.0 is outside the allowed range [0.0, 100.0]"


def test_out_of_range_integer(tmp_path):
    err = load_error(write(tmp_path / "c.toml", "[supervisor.heading_fit_gate]\nmin_fixes = 1\n"))
    assert err.where == "supervisor.heading_fit_gate.min_fixes"
    assert err.message == "1 is outside the allowed range [2, 100000]"


def test_range_bounds_are_inclusive(tmp_path):
    cfg = load_config(write(tmp_path / "c.toml", "[supervisor.heading]\nlambda_h = 100.0\n"))
    assert cfg.supervisor.heading.lambda_h == 100.0


def test_validate_problem_names_the_table(tmp_path):
    # b_min above the cascade preset's b_max = 0.0033
    p = write(tmp_path / "c.toml", "[supervisor.heading]\nb_min = 0.01\n")
    assert str(load_error(p)) == f"{p}: supervisor.heading: need 0 < b_min (0.01) <= b_max (0.0033)"


def test_non_finite_number(tmp_path):
    err = load_error(write(tmp_path / "c.toml", "[loop]\nrate_hz = inf\n"))
    assert err.message == "expected a finite number, got inf"


@pytest.mark.parametrize(
    "text",
    [
        "[loop]\nrate_hz = = 3\n",
        "[supervisor.heading]\nlamda_h = 0.5\n",
        '[observers.smo.xy]\nphi = "abc\\ndef"\n',
        '[observers.smo.xy]\nphi = """abc\nline two"""\n',
        "[supervisor.heading]\nb_min = 0.01\n",
        "[loop]\nrate_hz = 0.0\n",
        'base = "missing.toml"\n',
        "[[loop]]\nrate_hz = 1.0\n",
    ],
)
def test_config_error_message_is_a_single_line(tmp_path, text):
    err = load_error(write(tmp_path / "c.toml", text))
    assert "\n" not in str(err)
    assert str(err).startswith(str(tmp_path))


def test_config_error_is_a_value_error_with_parts(tmp_path):
    err = load_error(write(tmp_path / "c.toml", "[loop]\nrate_hz = 0.0\n"))
    assert isinstance(err, ValueError)
    assert err.source == str(tmp_path / "c.toml")
    assert err.where == "loop.rate_hz"
    assert str(err) == f"{err.source}: {err.where}: {err.message}"


# --------------------------------------------------------------------------- presets
def test_partial_heading_table_keeps_the_cascade_preset(tmp_path):
    cfg = load_config(write(tmp_path / "c.toml", "[supervisor.heading]\nlambda_h = 0.5\n"))
    h = cfg.supervisor.heading
    assert h.lambda_h == 0.5
    assert h.output_max == 120.0  # the cascade preset, not HeadingSmcParams' own 10.0
    assert h.output_min == -120.0
    assert HeadingSmcParams().output_max == 10.0  # (the two differ, so this test can fail)


def test_partial_surge_table_keeps_the_cascade_preset(tmp_path):
    cfg = load_config(write(tmp_path / "c.toml", "[supervisor.surge]\nphi = 2.0\n"))
    s = cfg.supervisor.surge
    assert s.phi == 2.0
    assert (s.output_offset, s.output_min, s.output_max) == (10.0, 0.0, 50.0)
    assert SurgeSmcParams().output_offset == 0.0


def test_partial_sim_axis_keeps_its_preset(tmp_path):
    cfg = load_config(write(tmp_path / "c.toml", "[sim.steering_axis]\ncoulomb_nm = 2.0\n"))
    ax = cfg.sim.steering_axis
    assert ax.coulomb_nm == 2.0
    assert (ax.min_deg, ax.max_deg, ax.load_spring_nm_per_rad) == (-140.0, 140.0, 2.0)


def test_partial_nested_table_keeps_sibling_tables(tmp_path):
    cfg = load_config(write(tmp_path / "c.toml", "[supervisor.failsafe.envelope]\nthrottle_max_deg = 40.0\n"))
    env = cfg.supervisor.failsafe.envelope
    assert env.throttle_max_deg == 40.0
    assert env.throttle_min_deg == -20.0
    assert cfg.supervisor.failsafe.gps_stale_s == 1.0


def test_build_with_defaults_instance():
    preset = HeadingSmcParams(output_min=-120.0, output_max=120.0)
    built = build(HeadingSmcParams, {"eta": 0.5}, "mem", "h", preset)
    assert built == dataclasses.replace(preset, eta=0.5)


def test_build_missing_required_key():
    @dataclasses.dataclass(frozen=True)
    class Needs:
        x: float

    with pytest.raises(ConfigError, match="mem: t.x: missing required key"):
        build(Needs, {}, "mem", "t")


# ---------------------------------------------------------------------------- base chain
def test_deep_merge_merges_tables_key_by_key():
    base = {"a": {"x": 1, "y": {"p": 1, "q": 2}}, "b": 1}
    over = {"a": {"y": {"q": 3}}, "c": 4}
    assert deep_merge(base, over) == {"a": {"x": 1, "y": {"p": 1, "q": 3}}, "b": 1, "c": 4}
    assert base == {"a": {"x": 1, "y": {"p": 1, "q": 2}}, "b": 1}  # not mutated


def test_base_chain_merges_key_by_key(tmp_path):
    write(tmp_path / "root.toml", "[supervisor.heading]\nlambda_h = 0.5\noutput_max = 100.0\n[loop]\nrate_hz = 50.0\n")
    write(tmp_path / "mid.toml", 'base = "root.toml"\n[supervisor.heading]\neta = 0.2\n')
    leaf = write(tmp_path / "leaf.toml", 'base = "mid.toml"\n[supervisor.heading]\nlambda_h = 0.7\n')
    h = load_config(leaf).supervisor.heading
    assert h.lambda_h == 0.7  # leaf over root
    assert h.eta == 0.2  # from mid
    assert h.output_max == 100.0  # from root
    assert h.output_min == -120.0  # nobody set it: the preset
    assert load_config(leaf).loop.rate_hz == 50.0


def test_base_is_relative_to_the_file_not_the_cwd(tmp_path, monkeypatch):
    write(tmp_path / "common" / "root.toml", "[loop]\nrate_hz = 25.0\n")
    leaf = write(tmp_path / "field" / "day1.toml", 'base = "../common/root.toml"\n')
    monkeypatch.chdir(tmp_path / "common")  # a cwd where "../common/root.toml" would not resolve the same
    assert load_config(leaf).loop.rate_hz == 25.0


def test_base_on_the_shipped_default(tmp_path):
    leaf = write(tmp_path / "field.toml", f'base = "{DEFAULT_CONFIG.as_posix()}"\n[supervisor.heading]\nlambda_h = 0.4\n')
    cfg = load_config(leaf)
    assert cfg.supervisor.heading.lambda_h == 0.4
    assert cfg.supervisor.heading.output_max == 120.0
    assert cfg.observers.smo.nominal_model == "coordinated_turn"  # only the default file sets this


def test_base_loop_is_an_error(tmp_path):
    a = write(tmp_path / "a.toml", 'base = "b.toml"\n')
    write(tmp_path / "b.toml", 'base = "a.toml"\n')
    err = load_error(a)
    assert err.where == "base"
    assert err.message == '"a.toml" loops back to a file of the base chain'
    assert err.source.endswith("b.toml")  # the file whose base key closes the loop


def test_base_pointing_to_itself_is_a_loop(tmp_path):
    a = write(tmp_path / "a.toml", 'base = "a.toml"\n')
    assert load_error(a).message == '"a.toml" loops back to a file of the base chain'


def test_missing_base_names_the_file_with_the_base_key(tmp_path):
    leaf = write(tmp_path / "leaf.toml", 'base = "gone.toml"\n')
    err = load_error(leaf)
    assert str(err) == f"{leaf}: base: \"gone.toml\" ({tmp_path / 'gone.toml'}): file not found"


def test_base_must_be_a_string(tmp_path):
    err = load_error(write(tmp_path / "leaf.toml", "base = 5\n"))
    assert (err.where, err.message) == ("base", "expected a file name, got an integer 5")


def test_invalid_toml_in_base_names_the_base(tmp_path):
    write(tmp_path / "root.toml", "[loop\n")
    err = load_error(write(tmp_path / "leaf.toml", 'base = "root.toml"\n'))
    assert err.source == str(tmp_path / "root.toml")
    assert "not valid TOML" in err.message


def test_wrong_value_in_the_base_file_is_reported_against_the_base(tmp_path):
    root = write(tmp_path / "root.toml", '[loop]\nrate_hz = "fast"\n')
    leaf = write(tmp_path / "leaf.toml", 'base = "root.toml"\n[supervisor.heading]\nlambda_h = 0.4\n')
    err = load_error(leaf)
    assert err.where == "loop.rate_hz"
    assert err.source == str(root)


# ----------------------------------------------------- files that are not config files, values shown
def _fifo(path: Path) -> Path:
    import os

    os.mkfifo(path)
    return path


def _loop(path: Path) -> Path:
    path.symlink_to(path.name)
    return path


@pytest.mark.parametrize(
    "make, reason",
    [
        (_fifo, "is a named pipe (FIFO), not a regular file"),  # opened without blocking
        (_loop, "a symlink loop (too many levels of symbolic links)"),
        (lambda p: p.mkdir() or p, "is a directory, not a config file"),
    ],
)
def test_a_path_that_is_not_a_config_file_is_one_line(tmp_path, make, reason):
    p = make(tmp_path / "c.toml")
    assert str(load_error(p)) == f"{p}: {reason}"


def test_a_device_is_refused_unread():
    assert str(load_error(Path("/dev/zero"))) == "/dev/zero: is a device, not a regular file"


def test_a_config_larger_than_the_limit_is_refused_unread(tmp_path):
    from hil.core.configuration import MAX_CONFIG_BYTES

    p = tmp_path / "huge.toml"
    with p.open("wb") as f:
        f.truncate(MAX_CONFIG_BYTES + 1)  # sparse: nothing is written
    assert str(load_error(p)) == f"{p}: larger than 16 MiB: not a config file"


@pytest.mark.parametrize(
    "base, reason",
    [
        ("fifo", "is a named pipe (FIFO), not a regular file"),
        ("loop", "a symlink loop (too many levels of symbolic links)"),
        ("/dev/zero", "is a device, not a regular file"),
        (".", "is a directory, not a config file"),
    ],
)
def test_a_base_that_cannot_be_read_names_the_file_with_the_base_key(tmp_path, base, reason):
    _fifo(tmp_path / "fifo")
    _loop(tmp_path / "loop")
    leaf = write(tmp_path / "leaf.toml", f'base = "{base}"\n')
    err = load_error(leaf)
    assert (err.source, err.where) == (str(leaf), "base")
    assert err.message == f'"{base}" ({tmp_path / base}): {reason}'


def test_a_base_with_a_nul_byte_is_one_line(tmp_path):
    leaf = write(tmp_path / "leaf.toml", 'base = "boat.toml\\u0000x"\n')
    assert str(load_error(leaf)) == (
        f'{leaf}: base: "boat.toml\\u0000x" ({tmp_path}/boat.toml\\u0000x): the file name holds a NUL byte')


def test_a_long_value_is_clipped_and_typed_in_words(tmp_path):
    p = write(tmp_path / "c.toml", f'[observers.smo.xy]\nphi = "{"A" * 100_000}"\n')
    message = load_error(p).message
    assert message.startswith('expected a number, got a string "AAAA')
    assert message.endswith("... (100000 characters)") and len(message) < 120


def test_a_date_is_shown_as_toml_writes_it(tmp_path):
    p = write(tmp_path / "c.toml", "[observers.smo.xy]\nphi = 1979-05-27\n")
    assert load_error(p).message == "expected a number, got a date 1979-05-27"
