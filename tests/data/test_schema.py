import json
import pickle

import numpy as np
import pytest
import yaml

from egotraj_data import schema
from egotraj_data.errors import SchemaError
from egotraj_data.text import normalize_description


def test_valid_record_passes(record_factory):
    schema.validate(record_factory())


def test_validator_names_the_offending_field(record_factory):
    rec = record_factory()
    rec["positions"] = rec["positions"][:, :2]
    with pytest.raises(SchemaError, match=r"field 'positions': expected shape \(T, 3\), got \(20, 2\)"):
        schema.validate(rec, where="shard-00000.tar")


def test_validator_gathers_every_problem(record_factory):
    rec = record_factory()
    del rec["verb"]
    rec["source"] = "epic"
    rec["fx"] = "300"
    rec["bogus"] = 1
    with pytest.raises(SchemaError) as e:
        schema.validate(rec)
    fields = [f for f, _ in e.value.problems]
    assert set(fields) == {"verb", "source", "fx", "bogus"}
    assert "one of ['egoexo4d', 'hot3d', 'synthetic']" in str(e.value)
    back = pickle.loads(pickle.dumps(e.value))  # as a process pool returns it: whole, not a BrokenProcessPool
    assert type(back) is SchemaError and back.problems == e.value.problems and str(back) == str(e.value)


def test_symbolic_dimensions_must_agree(record_factory):
    rec = record_factory(T=20)
    rec["rotvecs"] = rec["rotvecs"][:10]
    with pytest.raises(SchemaError, match="dimension T=10 disagrees with T=20 of field 'positions'"):
        schema.validate(rec)


@pytest.mark.parametrize(
    "field,value,message",
    [
        ("key", "synthetic.take.0", "no dots|datasets merges keys with dots"),
        ("rotvecs", None, "missing required field"),
        ("is_rigid", 1, "expected bool"),
        ("start_s", float("nan"), "must be finite"),
        ("positions", np.full((20, 3), np.nan, np.float32), "non-finite"),
        ("depth", np.zeros((4, 4), np.float32), "expected encoded bytes or an array of"),
    ],
)
def test_bad_values(record_factory, field, value, message):
    rec = record_factory()
    rec[field] = value
    with pytest.raises(SchemaError, match=message):
        schema.validate(rec)


def test_semantic_checks(record_factory):
    rec = record_factory()
    rec["rotvecs"] = rec["rotvecs"] + 0.1
    with pytest.raises(SchemaError, match="must be zero at t=0"):
        schema.validate(rec)
    rec = record_factory()
    rec["quaternions"] = rec["quaternions"][:, [3, 0, 1, 2]]  # scalar-first by mistake
    with pytest.raises(SchemaError, match="quaternions"):
        schema.validate(rec)
    rec = record_factory()
    rec["camera_poses"] = rec["camera_poses"].copy()
    rec["camera_poses"][0, 0, 3] = 0.5
    with pytest.raises(SchemaError, match="identity at t=0"):
        schema.validate(rec)


def test_features_follow_the_table():
    feats = schema.hf_features()
    scalar_names = [f.name for f in schema.scalar_fields()]
    assert list(feats["meta.json"]) == scalar_names
    for f in schema.FIELDS:
        assert schema.member_name(f) in feats
    assert feats["positions.npy"].shape == (None, 3)
    assert feats["camera_poses.npy"].shape == (None, 4, 4)
    assert feats["init_bbox.npy"].shape == (8, 3)
    assert all("." not in m.split(".", 1)[0] for m in schema.member_names())


def test_features_roundtrip_through_card_yaml():
    import datasets

    yaml_list = schema.card_features_yaml()
    back = datasets.Features._from_yaml_list(yaml.safe_load(yaml.safe_dump(yaml_list)))
    assert back == schema.hf_features()


def test_features_encode_a_record(record_factory):
    """A record's members, as the shard writer stores them, fit the declared Features."""
    rec = record_factory()
    feats = schema.hf_features()
    row = {"__key__": rec["key"], "meta.json": {f.name: rec.get(f.name) for f in schema.scalar_fields()}}
    for f in schema.FIELDS:
        if not f.is_scalar and not f.is_image and f.name in rec:
            row[schema.member_name(f)] = rec[f.name]
    row.update({"image.jpg": None, "depth.png": None, "mask.png": None, "frame_indices.npy": None})
    enc = feats.encode_example(row)
    assert enc["meta.json"]["verb"] == "pick up"
    assert np.asarray(enc["positions.npy"]).shape == (20, 3)


def test_table_formats():
    md = schema.table_markdown()
    assert "| `positions` | `positions.npy` | `positions` | float32 | (T, 3) | m | first_camera |" in md
    assert "| `fx` | `meta.json`[`fx`] | `fx` | float32 |" in md
    assert "| `image` | `image.jpg` | — | jpeg |" in md
    data = json.loads(schema.table_json())
    assert data["fields"][0]["name"] == "key"
    assert yaml.safe_load(schema.table_yaml())["schema_version"] == schema.SCHEMA_VERSION


@pytest.mark.parametrize(
    "text,expected",
    [("C picks up the mug from the table.", "picks up the mug from the table"),
     ("#C C opens the lid.", "opens the lid"), ("  C  puts   down the knife. ", "puts down the knife"),
     ("The man A holds a cup.", "The man A holds a cup")],
)
def test_normalize_description(text, expected):
    assert normalize_description(text) == expected


def test_quality_marks_symmetric_objects_and_is_optional(record_factory):
    schema.validate(record_factory())  # samples written before the field stay valid
    schema.validate(record_factory(quality="axis_symmetric", symmetry_axis=np.array([0, -0.6, -0.8], np.float32)))
    with pytest.raises(SchemaError, match="quality"):
        schema.validate(record_factory(quality="round"))
    with pytest.raises(SchemaError, match="symmetry_axis"):
        schema.validate(record_factory(quality="axis_symmetric", symmetry_axis=np.zeros(2, np.float32)))
    assert schema.FIELDS_BY_NAME["quality"].choices == schema.QUALITIES


def test_the_least_held_turn_per_step_is_optional_and_nan_where_not_measured(record_factory):
    T = len(record_factory()["positions"])
    sd = np.r_[np.nan, np.full(T - 1, 0.2)].astype(np.float32)  # step 0: no fit runs there
    axis = np.tile(np.array([0.0, 1.0, 0.0], np.float32), (T, 1))
    schema.validate(record_factory(turn_sd_deg=sd, turn_sd_axis=axis))
    with pytest.raises(SchemaError, match="'turn_sd_deg': contains 1 infinite"):
        schema.validate(record_factory(turn_sd_deg=np.r_[np.inf, sd[1:]].astype(np.float32), turn_sd_axis=axis))
    with pytest.raises(SchemaError, match="turn_sd_axis"):
        schema.validate(record_factory(turn_sd_deg=sd, turn_sd_axis=axis[:, :2]))
    with pytest.raises(SchemaError, match="turn_sd_deg"):  # one per step: its T is the trajectory's
        schema.validate(record_factory(turn_sd_deg=sd[:-1], turn_sd_axis=axis))
    assert not schema.FIELDS_BY_NAME["positions"].nan_missing  # elsewhere NaN stays an error
