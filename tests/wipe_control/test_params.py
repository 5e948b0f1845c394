"""bringup/params/wipe_control.yaml sets exactly the node's parameters, at their defaults."""

from pathlib import Path

import pytest
import yaml

from wipe_control.node import PARAMETERS

YAML = Path(__file__).resolve().parents[2] / "bringup" / "params" / "wipe_control.yaml"


def test_params_file_matches_the_node():
    params = yaml.safe_load(YAML.read_text())["/**"]["ros__parameters"]
    assert params.pop("use_sim_time") is True
    assert set(params) == set(PARAMETERS)
    for name, (default, description) in PARAMETERS.items():
        assert description
        assert params[name] == pytest.approx(default) if isinstance(default, float) else params[name] == default, name
