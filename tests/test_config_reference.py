"""The field reference (docs/configuration.md) is generated from the config dataclasses."""

from pathlib import Path

import pytest

from dynaroute_sumo.cli import main
from dynaroute_sumo.config import ConfigError, _build, field_reference, field_rows

DOC = Path(__file__).resolve().parents[1] / "docs" / "configuration.md"


def test_docs_configuration_is_current():
    assert DOC.read_text() == field_reference(), (
        "docs/configuration.md is out of date: run `dynaroute fields > docs/configuration.md`")


def test_fields_command_prints_the_reference(capsys):
    assert main(["fields"]) == 0
    assert capsys.readouterr().out == field_reference()


def test_every_field_has_a_row_with_its_metadata():
    sections = dict(field_rows())
    dmpc = {r["name"]: r for r in sections["controller.dmpc"]}
    assert dmpc["topology"]["allowed"] == "predecessor-leader, predecessor, two-predecessors"
    assert dmpc["horizon_steps"]["unit"] == "steps" and dmpc["horizon_steps"]["paper"] == "eq. 21"
    assert dmpc["cbf_alpha"]["allowed"] == "(0, 1]"
    # a section's docstring reference is inherited by its fields
    assert dmpc["gamma"]["paper"].startswith("eq. 22")
    assert {r["name"] for r in sections["platoons.<id>"]} >= {"lane", "spacing_m"}
    assert "sinusoid" in {r["name"]: r for r in sections["leader"]}["mode"]["allowed"]


@pytest.mark.parametrize("section, data, message", [
    ("controller", {"name": "pid"}, "expected one of dmpc, cacc, ploeg, acc, got 'pid'"),
    ("data", {"path_factors": ["speed"]}, "expected names among"),
    ("joint", {"scheme": "best"}, "expected one of none, joint"),
])
def test_choices_from_the_metadata_are_enforced(section, data, message):
    from dynaroute_sumo.config import ControllerConfig, DataConfig, JointConfig

    cls = {"controller": ControllerConfig, "data": DataConfig, "joint": JointConfig}[section]
    with pytest.raises(ConfigError, match=message) as err:
        _build(cls, data, section, "x.toml")
    assert err.value.field_name.startswith(section + ".")
