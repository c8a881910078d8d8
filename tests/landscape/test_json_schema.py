"""The JSON Schema of a spec file (``gcrl-hpo spec schema``, ``studies/landscape.schema.json``) is current, accepts
every spec the project ships and refuses what the loader refuses."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest
import tomllib
from typer.testing import CliRunner

from gcrl_hpo.cli.app import app
from gcrl_hpo.landscape.spec import landscape_json_schema, load_spec

STUDIES = Path(__file__).resolve().parents[2] / "studies"
SPEC_FILES = sorted(STUDIES.rglob("*.toml"))


@pytest.fixture(scope="module")
def validator() -> jsonschema.Draft202012Validator:
    schema = landscape_json_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def test_the_committed_schema_is_the_one_the_code_publishes():
    committed = json.loads((STUDIES / "landscape.schema.json").read_text(encoding="utf-8"))
    assert committed == landscape_json_schema(), "run: gcrl-hpo spec schema --out studies/landscape.schema.json"


def test_the_cli_prints_the_schema():
    result = CliRunner().invoke(app, ["spec", "schema"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output) == landscape_json_schema()


@pytest.mark.parametrize("path", SPEC_FILES, ids=[str(p.relative_to(STUDIES)) for p in SPEC_FILES])
def test_every_shipped_spec_loads_and_matches_the_schema_it_names(path, validator):
    text = path.read_text(encoding="utf-8")
    named = text.splitlines()[0].removeprefix("#:schema").strip()
    assert (path.parent / named).resolve() == STUDIES / "landscape.schema.json", "the file names the schema"
    load_spec(path)
    validator.validate(tomllib.loads(text))


@pytest.mark.parametrize(
    ("change", "where"),
    [
        ({"seed": 5}, "seed"),  # an unknown top-level key
        ({"design": {"size": "64"}}, "size"),
        ({"search_space": {"momentum": {"low": 0.1, "high": 0.9}}}, "momentum"),
        ({"agent_config": {"hiden": [64]}}, "hiden"),
        ({"phases": {"steps": [100.5]}}, "100.5"),
        ({"checkpoints": {"keep": "some"}}, "some"),
        ({"worker": {"compile": "yes"}}, "yes"),
    ],
)
def test_the_schema_refuses_what_the_loader_refuses(change, where, validator):
    data = tomllib.loads((STUDIES / "quickstart.toml").read_text(encoding="utf-8"))
    data.update(change)
    errors = list(validator.iter_errors(data))
    assert errors and any(where in str(e.message) or where in str(list(e.path)) for e in errors), errors
