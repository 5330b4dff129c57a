"""``docs/parameters.md`` is the reference the specs make, and it covers what every shipped scenario uses."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from vsc_ros import scenarios
from vsc_ros.cli.parameter_reference import markdown
from vsc_ros.scenarios.schema import acting_parameters

PAGE = Path(__file__).resolve().parents[1] / "docs" / "parameters.md"


def test_the_page_is_what_the_specs_make():
    assert PAGE.read_text() == markdown(), "docs/parameters.md is stale: vsc-ros params --markdown > docs/parameters.md"


def _documented_defaults() -> dict[str, str]:
    """name -> its default cell (first table row of that name: the scenario's and the laws' come first)."""
    rows = {}
    for match in re.finditer(r"^\| `([\w.]+)` \| \w+ \| ([^|]*) \|", PAGE.read_text(), re.M):
        rows.setdefault(match.group(1), match.group(2).strip())
    return rows


@pytest.mark.parametrize("name", scenarios.scenario_names())
def test_every_parameter_vsc_ros_params_lists_is_documented_with_its_default(name):
    documented = _documented_defaults()
    for parameter, (value, from_default) in acting_parameters(scenarios.load(name)).items():
        assert parameter in documented, f"{name}: {parameter} is not in docs/parameters.md"
        if from_default:   # the value vsc-ros params shows as "(default)" is the page's default
            cell = documented[parameter].strip("`")
            assert json.loads(cell) == value, (name, parameter, cell, value)
