from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from opal.app.config import DEFAULT_CONFIG_PATH, Config, dump_config, load_config, parse_override
from opal.config import StereoConfig
from opal.config_loader import ConfigError, dump_section


def test_load_config_default_yaml_matches_dataclass_defaults():
    assert dump_config(load_config(DEFAULT_CONFIG_PATH)) == dump_section(Config())


def test_load_config_default_has_thesis_values():
    config = load_config()
    assert config.stereo.num_disparities == 96
    assert config.stereo.block_size == 5
    assert config.stereo.uniqueness_ratio == 5
    assert config.stereo.mode == "SGBM_3WAY"  # measured against HH (README)
    assert config.camera.baseline_m == pytest.approx(0.040)
    assert config.zones.stop_m == pytest.approx(0.534)
    assert config.zones.danger_m == pytest.approx(0.486)
    assert config.zones.blind_m == pytest.approx(0.346)
    assert config.classify.obstacle_height_m == pytest.approx(0.030)
    assert config.stereo_error.k_px == pytest.approx(1.0)  # measured for this detector (docs/architecture.md)


def test_the_rover_config_is_the_defaults_with_one_matcher():
    rover = dump_config(load_config(DEFAULT_CONFIG_PATH.parent / "rover.yaml"))
    default = dump_config(load_config(DEFAULT_CONFIG_PATH))
    changed = {
        (section, key)
        for section in default
        for key in default[section]
        if rover[section][key] != default[section][key]
    }
    assert changed == {("stereo", "left_right")} and rover["stereo"]["left_right"] == "sgbm"


def test_load_config_partial_file_keeps_other_defaults(tmp_path: Path):
    path = tmp_path / "site.yaml"
    path.write_text("stereo:\n  block_size: 7\n")
    config = load_config(path)
    assert config.stereo.block_size == 7
    assert config.stereo.num_disparities == 96


def test_load_config_reads_exponent_numbers_without_a_dot():
    # YAML 1.1 reads 1e-4 as a string; a user writing it means the number
    config = load_config(None, ["cluster.min_area_m2=1e-4", "camera.baseline_m=4E-2"])
    assert config.cluster.min_area_m2 == pytest.approx(1e-4)
    assert config.camera.baseline_m == pytest.approx(0.04)


def test_load_config_overrides_apply_in_order():
    config = load_config(None, ["stereo.block_size=7", "stereo.block_size=9", "stereo.mode=SGBM_3WAY"])
    assert config.stereo.block_size == 9
    assert config.stereo.mode == "SGBM_3WAY"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("stereo:\n  blocksize: 5\n", r"stereo\.blocksize: unknown key .*site\.yaml"),
        ("stereoo:\n  block_size: 5\n", r"stereoo: unknown section .*site\.yaml"),
        ("stereo:\n  block_size: 6\n", r"stereo\.block_size: must be odd"),
        ("stereo:\n  num_disparities: 100\n", r"stereo\.num_disparities: must be a positive multiple of 16"),
        ("stereo:\n  block_size: 5.5\n", r"stereo\.block_size: must be an integer"),
        ("stereo:\n  block_size: true\n", r"stereo\.block_size: must be an integer"),
        ("stereo:\n  mode: FAST\n", r"stereo\.mode: must be one of"),
        ("stereo:\n  wls_discontinuity_radius_px: -1\n", r"stereo\.wls_discontinuity_radius_px: must be >= 0"),
        ("stereo:\n  restore_rock_tops: 3\n", r"stereo\.restore_rock_tops: must be true or false"),
        ("stereo:\n  right_downscale: 4\n", r"stereo\.right_downscale: must be 1 or 2, got 4"),
        ("classify:\n  shaded_face_share: 0\n", r"classify\.shaded_face_share: must be in \(0, 1\]"),
        ("cluster:\n  silhouette_min_share: 1.5\n", r"cluster\.silhouette_min_share: must be in \[0, 1\]"),
        ("synth:\n  supersample: 0\n", r"synth\.supersample: must be in \[1, 4\]"),
        ("camera:\n  baseline_m: fourty\n", r"camera\.baseline_m: must be a number"),
        ("camera:\n  baseline_m: .nan\n", r"camera\.baseline_m: must be finite"),
        ("zones:\n  stop_m: 0.3\n", r"zones\.stop_m: the zone lines must satisfy"),
        ("stereo: 5\n", r"stereo: must be a mapping"),
        ("- a\n- b\n", r"must be a mapping of sections"),
        ("stereo: [\n", r"not valid YAML at line"),
    ],
)
def test_load_config_bad_file_names_key_and_file(tmp_path: Path, text: str, match: str):
    path = tmp_path / "site.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_config(path)


def test_load_config_missing_file_names_it(tmp_path: Path):
    with pytest.raises(ConfigError, match=r"nope\.yaml: cannot read the config file"):
        load_config(tmp_path / "nope.yaml")


def test_load_config_bad_override_names_set():
    with pytest.raises(ConfigError, match=r"stereo\.block_size: must be odd .*--set stereo\.block_size=4"):
        load_config(None, ["stereo.block_size=4"])


@pytest.mark.parametrize("text", ["stereo", "stereo=5", ".x=1", "stereo.=1"])
def test_parse_override_malformed_raises(text: str):
    with pytest.raises(ConfigError, match="expected section.key=value"):
        parse_override(text)


def test_load_config_dbscan_without_scikit_learn_names_the_install(monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "sklearn" else real(name, *a))
    with pytest.raises(ConfigError, match=r"cluster\.method: dbscan needs scikit-learn.*pip install '\.\[dbscan\]'"):
        load_config(None, ["cluster.method=dbscan"])


def test_stereo_config_rejects_p1_not_below_p2():
    with pytest.raises(ValueError, match="p1_per_block_area"):
        StereoConfig(p1_per_block_area=64, p2_per_block_area=8)


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=200))
def test_load_config_arbitrary_text_gives_config_or_config_error(tmp_path_factory, text: str):
    path = tmp_path_factory.mktemp("cfg") / "fuzz.yaml"
    path.write_text(text, encoding="utf-8")
    try:
        config = load_config(path)
    except ConfigError as exc:
        assert "fuzz.yaml" in str(exc) or "--set" in str(exc)
    else:
        assert isinstance(config, Config)


yaml_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**6), 10**6) | st.floats(allow_nan=True) | st.text(max_size=8),
    lambda children: st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=10,
)


@settings(max_examples=200, deadline=None)
@given(
    st.dictionaries(
        st.sampled_from(["stereo", "camera", "zones", "roi"]),
        st.dictionaries(
            st.sampled_from(["block_size", "mode", "baseline_m", "stop_m", "horizon_margin_px", "bogus"]),
            yaml_values,
            max_size=3,
        ),
        max_size=3,
    )
)
def test_load_config_fuzzed_sections_only_raise_config_error(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("cfg") / "fuzz.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    try:
        config = load_config(path)
    except ConfigError as exc:
        assert str(exc).split(":")[0].split(".")[0] in data
        return
    # loaded: every key given was a known one, and the config holds the value given for it
    for section, values in data.items():
        assert "bogus" not in values
        for key, value in values.items():
            assert getattr(getattr(config, section), key) == value, (section, key)
