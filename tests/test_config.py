"""The config tree: generic loading, its generated schema and doc table, errors, the hash.

Every test iterates over the sections and fields as they are *now*, so fields added to or removed
from the config dataclasses are covered without editing this file.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from actfovea_replay import config_schema
from actfovea_replay.bounds import CheckedSection
from actfovea_replay.config import ActFoveaConfig, config_sections, field_types
from actfovea_replay.config import config_hash as audit_config_hash
from actfovea_replay.config_schema import (
    build_config_schema,
    config_table_markdown,
    field_comments,
    replace_table,
    schema_text,
)
from actfovea_replay.errors import ConfigError, ExitCode
from actfovea_replay.schemas import load_schema, schema_dir

REGENERATE = "python -m actfovea_replay.config_schema --write"
ROOT = Path(__file__).resolve().parent.parent
SCHEMA = build_config_schema()
FIELDS = [
    (section, key, spec)
    for section, body in SCHEMA["properties"].items()
    for key, spec in body["properties"].items()
]
FIELD_IDS = [f"{section}.{key}" for section, key, _ in FIELDS]


def _numeric(spec: dict[str, Any]) -> bool:
    kinds = spec.get("type")
    kinds = kinds if isinstance(kinds, list) else [kinds]
    return "number" in kinds or "integer" in kinds


def _is_int(spec: dict[str, Any]) -> bool:
    kinds = spec.get("type")
    return "integer" in (kinds if isinstance(kinds, list) else [kinds])


def _load_text(tmp_path: Path, text: str, name: str = "bad.yaml") -> ActFoveaConfig:
    path = tmp_path / name
    path.write_text(text)
    return ActFoveaConfig.load(path)


# --------------------------------------------------------------- the schema and the doc table


def test_committed_schema_is_the_generated_one():
    committed = (schema_dir() / "config.schema.json").read_text(encoding="utf-8")
    assert json.loads(committed) == SCHEMA, f"schemas/config.schema.json is stale: {REGENERATE}"
    assert committed == schema_text(), f"schemas/config.schema.json is not formatted: {REGENERATE}"


def test_doc_table_is_the_generated_one():
    doc = ROOT / "docs" / "method.md"
    if not doc.is_file():
        pytest.skip("no docs/method.md (not a source checkout)")
    text = doc.read_text(encoding="utf-8")
    assert replace_table(text, config_table_markdown()) == text, (
        f"the config table of docs/method.md is stale: {REGENERATE}"
    )


def test_check_command_passes_on_the_checkout_and_fails_on_a_stale_schema(tmp_path, capsys):
    assert config_schema.main(["--check"]) == 0
    stale = tmp_path / "config.schema.json"
    stale.write_text("{}\n")
    doc = tmp_path / "absent.md"
    assert config_schema.main(["--check", "--schema", str(stale), "--doc", str(doc)]) == 1
    assert "out of date" in capsys.readouterr().err
    assert config_schema.main(["--write", "--schema", str(stale), "--doc", str(doc)]) == 0
    assert stale.read_text() == schema_text()
    assert config_schema.main(["--check", "--schema", str(stale), "--doc", str(doc)]) == 0


def test_markdown_lists_every_field_once(capsys):
    assert config_schema.main(["--markdown"]) == 0
    table = capsys.readouterr().out
    for name in FIELD_IDS:
        assert table.count(f"| `{name}` |") == 1, name


def test_schema_covers_exactly_the_dataclass_fields():
    assert list(SCHEMA["properties"]) == list(config_sections())
    assert SCHEMA["additionalProperties"] is False
    for name, section in config_sections().items():
        body = SCHEMA["properties"][name]
        assert body["additionalProperties"] is False
        assert list(body["properties"]) == list(field_types(section))


@pytest.mark.parametrize(("section", "key", "spec"), FIELDS, ids=FIELD_IDS)
def test_every_field_is_documented(section, key, spec):
    assert spec["description"], (
        f"{section}.{key} has no comment above it in its dataclass; add one, then {REGENERATE}"
    )


def test_defaults_validate_against_the_schema():
    document = ActFoveaConfig().to_dict()
    jsonschema.Draft202012Validator(load_schema("config")).validate(document)
    for section, key, spec in FIELDS:
        assert spec["default"] == document[section][key]


def test_field_comments_parser():
    @dataclass(frozen=True)
    class Example:
        # First line
        # and second line.
        a: int = 1
        b: int = 2

        # Separate group.
        c: float = 0.5  # with a trailing note
        d: tuple[int, ...] = (
            1,  # not a description
        )

        e: bool = False

    comments = field_comments(Example)
    assert comments == {
        "a": "First line and second line.",
        "b": "First line and second line.",
        "c": "Separate group. with a trailing note",
        "d": "Separate group. with a trailing note",
        "e": "",
    }


# ------------------------------------------------------------- the bounds agree with the code


def _outside(spec: dict[str, Any]) -> list[Any]:
    """Values just outside each bound of a numeric field."""
    step = 1 if _is_int(spec) else 1e-6
    values: list[Any] = []
    if "minimum" in spec:
        values.append(spec["minimum"] - step)
    if "exclusiveMinimum" in spec:
        values.append(spec["exclusiveMinimum"])
    if "maximum" in spec:
        values.append(spec["maximum"] + step)
    if "exclusiveMaximum" in spec:
        values.append(spec["exclusiveMaximum"])
    return values


def _inside_edges(spec: dict[str, Any]) -> list[Any]:
    step = 1 if _is_int(spec) else 1e-6
    values: list[Any] = []
    for bound, offset in (
        ("minimum", 0),
        ("exclusiveMinimum", step),
        ("maximum", 0),
        ("exclusiveMaximum", -step),
    ):
        if bound in spec:
            values.append(spec[bound] + offset)
    return values


def _construct(section: str, key: str, value: Any) -> Any:
    return config_sections()[section](**{key: value})


NUMERIC = [(s, k, spec) for s, k, spec in FIELDS if _numeric(spec)]
NUMERIC_IDS = [f"{s}.{k}" for s, k, _ in NUMERIC]


@pytest.mark.parametrize(("section", "key", "spec"), NUMERIC, ids=NUMERIC_IDS)
def test_schema_bounds_match_the_dataclass_checks(section, key, spec):
    """The schema refuses what the section's own __post_init__ refuses, and no more."""
    kind = int if _is_int(spec) else float
    for value in _inside_edges(spec):
        _construct(section, key, kind(value))  # accepted by the dataclass
        ActFoveaConfig.from_dict({section: {key: value}})  # and by the schema
    for value in _outside(spec):
        with pytest.raises(ConfigError):
            _construct(section, key, kind(value))
    if "minimum" not in spec and "exclusiveMinimum" not in spec:
        hint = f"{section}.{key} refuses -1 but the schema allows it: add a bound to BOUNDS"
        try:
            _construct(section, key, kind(-1))
        except ConfigError:
            pytest.fail(hint)


# ------------------------------------------------------------------------ loading and errors


def test_round_trip_of_the_defaults():
    config = ActFoveaConfig()
    assert ActFoveaConfig.from_dict(config.to_dict()) == config
    assert ActFoveaConfig.from_dict({}) == config


def test_partial_config_keeps_the_other_defaults(tmp_path):
    section, key, spec = next(item for item in NUMERIC if _is_int(item[2]))
    value = spec["default"] + 1
    config = _load_text(tmp_path, f"{section}:\n  {key}: {value}\n", "partial.yaml")
    defaults = ActFoveaConfig()
    expected = replace(defaults, **{section: replace(getattr(defaults, section), **{key: value})})
    assert config == expected
    for other in config_sections():
        if other != section:
            assert getattr(config, other) == getattr(defaults, other)


def test_json_lists_become_tuples_and_null_is_kept():
    kinematics = ActFoveaConfig.from_dict({"kinematics": {"tcp_link_candidates": ["a", "b"]}})
    assert kinematics.kinematics.tcp_link_candidates == ("a", "b")
    for section, key, spec in FIELDS:
        if spec.get("type") == ["array", "null"]:
            config = ActFoveaConfig.from_dict({section: {key: None}})
            assert getattr(getattr(config, section), key) is None


def test_integral_floats_and_ints_are_normalized():
    section, key, spec = next(item for item in NUMERIC if _is_int(item[2]))
    value = float(spec["default"])
    loaded = getattr(getattr(ActFoveaConfig.from_dict({section: {key: value}}), section), key)
    assert type(loaded) is int
    section, key, spec = next(item for item in NUMERIC if not _is_int(item[2]))
    config = ActFoveaConfig.from_dict({section: {key: 1}})
    assert type(getattr(getattr(config, section), key)) is float
    assert config.to_dict()[section][key] == 1.0


@pytest.mark.parametrize(
    ("text", "where", "hint"),
    [
        ("ingest:\n  world_fram: map\n", "ingest.world_fram", "did you mean 'world_frame'"),
        ("temporl:\n  work_size: 32\n", "temporl", "did you mean 'temporal'"),
    ],
)
def test_a_typo_key_fails_naming_section_and_key(tmp_path, text, where, hint):
    with pytest.raises(ConfigError) as caught:
        _load_text(tmp_path, text)
    message = str(caught.value)
    assert message.startswith(f"bad.yaml: invalid config at {where}: ")
    assert "Additional properties are not allowed" in message
    assert hint in message
    assert "\n" not in message
    assert caught.value.exit_code == ExitCode.USAGE == 2


@pytest.mark.parametrize(("section", "key", "spec"), FIELDS, ids=FIELD_IDS)
def test_a_typo_key_fails_in_every_section(section, key, spec):
    with pytest.raises(ConfigError, match=rf"at {section}\.{key}x: .*did you mean '{key}'"):
        ActFoveaConfig.from_dict({section: {key + "x": spec["default"]}})


def _wrong_type(spec: dict[str, Any]) -> Any:
    kinds = spec.get("type")
    kinds = kinds if isinstance(kinds, list) else [kinds]
    if "string" in kinds or "enum" in spec:
        return 17
    if "array" in kinds:
        return "not-a-list"
    return "abc"  # booleans and numbers


@pytest.mark.parametrize(("section", "key", "spec"), FIELDS, ids=FIELD_IDS)
def test_a_wrong_type_fails_naming_the_key(section, key, spec):
    with pytest.raises(ConfigError) as caught:
        ActFoveaConfig.from_dict({section: {key: _wrong_type(spec)}}, file="c.yaml")
    message = str(caught.value)
    assert message.startswith(f"c.yaml: invalid config at {section}.{key}: ")
    assert "\n" not in message
    assert caught.value.exit_code == 2


@pytest.mark.parametrize(("section", "key", "spec"), NUMERIC, ids=NUMERIC_IDS)
def test_an_out_of_bounds_value_fails_naming_the_key(section, key, spec):
    for value in [*_outside(spec), math.nan, math.inf]:
        with pytest.raises(ConfigError) as caught:
            ActFoveaConfig.from_dict({section: {key: value}})
        message = str(caught.value)
        assert f"invalid config at {section}.{key}: " in message, message
        assert "\n" not in message
        assert caught.value.exit_code == 2


def test_a_cross_field_check_of_a_section_names_the_key():
    # The schema cannot say "the motion dims must not contain the gripper dim"; the section can.
    with pytest.raises(ConfigError, match=r"invalid config at chunk_geometry\.motion_dims: "):
        ActFoveaConfig.from_dict({"chunk_geometry": {"motion_dims": [0, 1], "gripper_dim": 1}})


def test_non_mapping_documents_and_sections_fail(tmp_path):
    with pytest.raises(ConfigError, match=r"invalid config at ingest: .*is not of type 'object'"):
        ActFoveaConfig.from_dict({"ingest": [1, 2]})
    with pytest.raises(ConfigError, match=r"bad\.yaml: config must be a mapping"):
        _load_text(tmp_path, "- a\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: cannot read config"):
        _load_text(tmp_path, "ingest: [\n")


def test_a_yaml_exponent_without_a_dot_gets_a_hint(tmp_path):
    section, key, _ = next(item for item in NUMERIC if not _is_int(item[2]))
    with pytest.raises(ConfigError, match=r"write 1\.0e-3"):
        _load_text(tmp_path, f"{section}:\n  {key}: 1e-3\n")


# ------------------------------------------------------------------------- random configs


def _value(spec: dict[str, Any]) -> st.SearchStrategy[Any]:
    kinds = spec.get("type")
    kinds = kinds if isinstance(kinds, list) else [kinds]
    options: list[st.SearchStrategy[Any]] = []
    if "enum" in spec:
        return st.sampled_from(spec["enum"])
    if "null" in kinds:
        options.append(st.none())
    if "boolean" in kinds:
        options.append(st.booleans())
    if "string" in kinds:
        options.append(st.text("abcxyz_", min_size=spec.get("minLength", 0), max_size=8))
    if "integer" in kinds or "number" in kinds:
        low = spec.get("minimum", spec.get("exclusiveMinimum", -100))
        high = spec.get("maximum", spec.get("exclusiveMaximum", 100))
        if "integer" in kinds:
            low = low + 1 if "exclusiveMinimum" in spec else low
            options.append(st.integers(min_value=math.ceil(low), max_value=math.floor(high)))
        else:
            options.append(
                st.floats(
                    min_value=low,
                    max_value=high,
                    exclude_min="exclusiveMinimum" in spec,
                    exclude_max="exclusiveMaximum" in spec,
                    allow_nan=False,
                )
            )
    if "array" in kinds:
        items = _value(spec["items"])
        options.append(
            st.lists(
                items,
                min_size=spec.get("minItems", 0),
                max_size=5,
                unique=spec.get("uniqueItems", False),
            )
        )
    return st.one_of(options)


DOCUMENTS = st.fixed_dictionaries(
    {},
    optional={
        section: st.fixed_dictionaries(
            {}, optional={key: _value(spec) for key, spec in body["properties"].items()}
        )
        for section, body in SCHEMA["properties"].items()
    },
)


@settings(max_examples=60, suppress_health_check=[HealthCheck.too_slow])
@given(DOCUMENTS)
def test_any_valid_document_round_trips(document):
    try:
        config = ActFoveaConfig.from_dict(document)
    except ConfigError:
        # A section's cross-field checks (e.g. chunk_geometry's gripper dim among the motion
        # dims) may refuse a schema-valid document; single-field bounds are tested above.
        assume(False)
        raise
    dumped = config.to_dict()
    jsonschema.Draft202012Validator(load_schema("config")).validate(dumped)
    assert ActFoveaConfig.from_dict(dumped) == config
    assert ActFoveaConfig.from_dict(json.loads(json.dumps(dumped))).config_hash() == (
        config.config_hash()
    )
    for section, values in document.items():
        for key, value in values.items():
            assert dumped[section][key] == value


# ------------------------------------------------------------------------------ the hash


def test_config_hash_is_sha256_of_the_canonical_json():
    config = ActFoveaConfig()
    digest = config.config_hash()
    assert digest.startswith("sha256:") and len(digest) == 71
    assert digest == audit_config_hash(config.to_dict())
    section, key, spec = next(item for item in NUMERIC if _is_int(item[2]))
    changed = ActFoveaConfig.from_dict({section: {key: spec["default"] + 1}})
    assert changed.config_hash() != digest
    assert ActFoveaConfig.from_dict(config.to_dict()).config_hash() == digest


def test_sections_are_frozen_dataclasses():
    for section in config_sections().values():
        assert dataclasses.is_dataclass(section)
        params = section.__dataclass_params__  # type: ignore[attr-defined]
        assert params.frozen, section.__name__
        if issubclass(section, CheckedSection):
            names = {spec.name for spec in fields(section)}
            stale = set(section._positive) | set(section._unit)
            assert stale <= names, f"{section.__name__} checks fields it lacks: {stale - names}"
