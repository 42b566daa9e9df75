"""Pipeline configs are checked whole when loaded: every key, backend, parameter name and type."""

from __future__ import annotations

import pytest
from egotraj_builders.config import PRESETS, load_config
from egotraj_builders.registry import REGISTRIES, check_value

from egotraj_data.errors import BackendNotFoundError


@pytest.mark.parametrize("over,exc,match", [
    ({"track": {"backend": "lk", "params": {"windw": 3}}}, TypeError, r"track backend 'lk': unknown parameter 'windw'"),
    ({"trak": {"backend": "lk"}}, ValueError, r"unknown key 'trak'; stages: describe, rigidity"),
    ({"track": {"backend": "spatracker"}}, BackendNotFoundError, "Available: external, lk, none"),
    ({"camera": {"backend": "registration", "params": {"icp_voxelz": [0.02]}}}, TypeError,
     "unknown parameter 'icp_voxelz'"),
    ({"camera": {"backend": "registration", "params": {"preset": "papr"}}}, TypeError,
     r"parameter 'preset' must be 'egotraj' \| 'paper' \| 'release', got str 'papr'"),
    ({"motion": {"backend": "tracks", "params": {"motion_init": "bogus"}}}, TypeError,
     r"parameter 'motion_init' must be 'kabsch' \| 'pnp' \| 'joint'"),
    ({"motion": {"backend": "tracks", "params": {"depth_window": "3"}}}, TypeError,
     "parameter 'depth_window' must be int, got str '3'"),
    ({"motion": {"backend": "tracks", "params": {"refine": 1}}}, TypeError, "parameter 'refine' must be bool"),
    ({"calibrate": {"backend": "plane", "params": {"rnig_px": 3}}}, TypeError, "unknown parameter 'rnig_px'"),
    ({"calibrate": {"backend": "plane", "params": {"photometric": {"itres": 3}}}}, TypeError,
     r"calibrate backend 'plane', 'photometric': unknown parameter 'itres'"),
    ({"curate": {"min_seg_score": "high"}}, ValueError, "curate.min_seg_score must be float"),
    ({"curate": {"min_sg_score": 0.2}}, ValueError, "curate has no key 'min_sg_score'"),
    ({"n_points": 12.5}, ValueError, "'n_points' must be int, got float 12.5"),
    ({"flying_rel": "0.1"}, ValueError, "'flying_rel' must be float, got str"),
    ({"flying_rel": -0.1}, ValueError, "flying_rel >= 0"),
    ({"lead_in_s": -0.5}, ValueError, "lead_in_s >= 0"),
    ({"depth": {"backend": "sensor", "extra": 1}}, ValueError, r"stage 'depth' has unknown key\(s\) \['extra'\]"),
    ({"depth": ["sensor"]}, ValueError, r"stage 'depth' needs \{backend: NAME"),
])
def test_bad_configs_are_rejected_at_load_naming_the_key(over, exc, match):
    with pytest.raises(exc, match=match):
        load_config("egotraj", over)


def test_every_problem_of_a_backend_is_listed_with_what_it_accepts():
    with pytest.raises(TypeError) as e:
        load_config("egotraj", {"track": {"backend": "lk", "params": {"windw": 3, "levels": "4"}}})
    msg = str(e.value)
    assert "unknown parameter 'windw'" in msg and "parameter 'levels' must be int" in msg
    assert "it accepts max_points: int, window: int, levels: int" in msg


def test_good_overrides_and_presets():
    cfg = load_config("egotraj", {"depth": "oracle", "curate": {"min_seg_score": 0.5}, "n_points": 1024,
                                  "camera": {"backend": "registration", "params": {"icp_voxels": [0.03, 0.015]}}})
    assert cfg.depth.backend == "oracle" and cfg.curate.min_seg_score == 0.5 and cfg.n_points == 1024
    assert cfg.curate.min_points == 12  # untouched thresholds keep their defaults
    for preset in ("paper", "release"):
        assert load_config(preset).camera.params["preset"] == preset


def test_params_hash_covers_every_stage_and_option():
    base = PRESETS["egotraj"].params_hash()
    assert load_config("egotraj", {"flying_rel": 1}).flying_rel == 1  # an int is a float here
    for over in ({"localize": "window"}, {"describe": "oracle"}, {"n_points": 4096}, {"curate": {"min_points": 20}},
                 {"flying_rel": 0.0},
                 {"motion": {"backend": "tracks", "params": {"refine": False}}}):
        assert load_config("egotraj", over).params_hash() != base, over
    assert load_config("egotraj", {}).params_hash() == base


def test_yaml_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "b.yaml"
    bad.write_text("depth: {backend: oracle\n")
    with pytest.raises(ValueError, match=r"b.yaml: not valid YAML at line 2"):
        load_config("egotraj", bad)
    bad.write_text("- depth\n")
    with pytest.raises(ValueError, match=r"b\.yaml: must be a mapping"):
        load_config("egotraj", bad)


def test_every_registered_backend_resolves_and_its_defaults_type_check():
    import inspect
    import typing

    for stage, reg in REGISTRIES.items():
        for name in reg.names():
            cls = reg.resolve(name)
            hints = typing.get_type_hints(cls.__init__)
            for p in inspect.signature(cls.__init__).parameters.values():
                if p.kind is p.KEYWORD_ONLY:
                    assert p.name in hints, f"{stage}/{name}: parameter {p.name} has no annotation"
                    if p.default is not p.empty:  # a required parameter has no default to check
                        assert check_value(p.default, hints[p.name]), f"{stage}/{name}: default of {p.name}"


@pytest.mark.parametrize("value,tp,ok", [(1, float, True), (True, float, False), (True, int, False),
                                         ([0.1, 2], list[float], True), (["a"], list[float], False),
                                         (None, "int | None", True), ("x", "int | None", False)])
def test_check_value(value, tp, ok):
    tp = eval(tp) if isinstance(tp, str) else tp  # a literal annotation
    assert check_value(value, tp) is ok
