"""Every key of bringup/params/<node>.yaml names a parameter the node declares, with a value of
its type; the nodes that declare theirs from dataclasses give each a description."""

from __future__ import annotations

import importlib
from pathlib import Path

import pytest
import yaml

from wipe_ros import params

PARAMS = Path(__file__).resolve().parents[2] / "bringup" / "params"
NODES = {
    "wipe_control": "wipe_control.node",
    "wipe_trajopt": "wipe_trajopt.node",
    "wipe_perception": "wipe_perception.node",
    "wipe_planner": "wipe_planner.node",
    "wipe_executive": "wipe_planner.executive",
    "wipe_sim": "wipe_sim.node",
}


def flat(tree: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in tree.items():
        out.update(flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {prefix + k: v})
    return out


def declared(module) -> dict:
    """name -> default of every parameter the node declares."""
    if hasattr(module, "CONFIGS"):
        specs = [s for c in module.CONFIGS for s in params.specs(c)]
        assert all(s.description for s in specs), [s.name for s in specs if not s.description]
        return {s.name: params.to_ros(s.default) for s in specs}
    return {name: default for name, (default, _) in module.PARAMETERS.items()}


@pytest.mark.parametrize("node", sorted(NODES))
def test_every_yaml_key_names_a_parameter_of_its_type(node):
    module = importlib.import_module(NODES[node])
    defaults = declared(module)
    given = flat(yaml.safe_load((PARAMS / f"{node}.yaml").read_text())["/**"]["ros__parameters"])
    given.pop("use_sim_time", None)
    unknown = set(given) - set(defaults)
    assert not unknown, f"{node}.yaml sets parameters the node does not declare: {sorted(unknown)}"
    for name, value in given.items():
        like = defaults[name]
        assert type(value) is type(like) or (isinstance(like, float) and type(value) is int), (name, value, like)


LIVE_CHANGE = """
import json, rclpy
from rclpy.parameter import Parameter
from wipe_planner.executive import Executive
rclpy.init()
node = Executive()
bad = node.set_parameters([Parameter("task", Parameter.Type.STRING, "dishes")])[0]
task_after = node.rules.task
ok = node.set_parameters([Parameter("criterion.tolerance_px", Parameter.Type.INTEGER, 3)])[0]
print(json.dumps({"bad": [bad.successful, bad.reason], "task": task_after, "ok": ok.successful,
                  "tolerance": node._rules("spills", 7).criterion.tolerance_px}))
node.destroy_node()
rclpy.try_shutdown()
"""


def test_a_live_change_is_checked_by_the_config_and_applied():
    """ros2 param set on the executive (in its own process, so that this one's rclpy is left
    alone): a value its Rules refuse is refused with their reason; an accepted one is what the
    next goal uses."""
    import json
    import subprocess
    import sys

    from wipe_ros import rosenv

    out = subprocess.run(
        [sys.executable, "-c", LIVE_CHANGE], env=rosenv.child_env(), capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["bad"][0] is False and "unknown task 'dishes'" in got["bad"][1]
    assert got["task"] == "crumbs"
    assert got["ok"] is True and got["tolerance"] == 3


def test_docs_parameters_md_is_current():
    """docs/parameters.md is what `python -m wipe_ros.params --all` prints today."""
    current = (PARAMS.parents[1] / "docs" / "parameters.md").read_text()
    assert current == params.document(), "run: python -m wipe_ros.params --all > docs/parameters.md"
