"""The shipped Foxglove layout refers only to channels and fields a PhyPush recording has.

Foxglove itself is not available to the tests; these checks catch a renamed channel or proto
field, a panel missing from the layout tree, or a script reading a field that does not exist.
"""
from __future__ import annotations

import json
import re

from phypush_data.recording import channels
from phypush_data.replay import FOXGLOVE_LAYOUT

LAYOUT = json.loads(FOXGLOVE_LAYOUT.read_text())
SCRIPTS = {node["name"]: node["sourceCode"] for node in LAYOUT["userNodes"].values()}


def _script_topics() -> dict[str, str]:
    """output topic -> source of each user script."""
    out = {}
    for source in SCRIPTS.values():
        out[re.search(r'export const output = "([^"]+)"', source).group(1)] = source
    return out


def _panels(tree) -> set[str]:
    if isinstance(tree, str):
        return {tree}
    return _panels(tree["first"]) | _panels(tree["second"])


def test_every_configured_panel_is_in_the_layout_tree():
    assert _panels(LAYOUT["layout"]) == set(LAYOUT["configById"])


def test_scripts_read_real_channels_and_proto_fields():
    for name, source in SCRIPTS.items():
        inputs = json.loads(re.search(r"export const inputs = (\[[^\]]*\])", source).group(1))
        assert inputs, name
        for topic in inputs:
            assert topic in channels.SCHEMAS, f"{name} reads unknown channel {topic}"
            fields = {f.name for f in channels.SCHEMAS[topic].DESCRIPTOR.fields}
            used = set(re.findall(r"\bm\.(\w+)", source))
            assert used and used <= fields, f"{name}: {used - fields} not in {topic}'s schema"


def test_plots_use_script_outputs_with_slicing_and_the_3d_panel_uses_tf():
    outputs = _script_topics()
    for panel, config in LAYOUT["configById"].items():
        if panel.startswith("Plot!"):
            assert config["xAxisVal"] == "currentCustom"  # one block (push) at the playhead
            for path in [config["xAxisPath"], *config["paths"]]:
                topic, field = re.fullmatch(r"(/[\w/]+)\.(\w+)\[:\]", path["value"]).groups()
                assert topic in outputs, path
                assert re.search(rf"\b{field}: number\[\]", outputs[topic]), f"{field} is not a script output"
        if panel.startswith("3D!"):
            assert config["followTf"] == channels.WORLD_FRAME
            assert config["scene"]["transforms"]["enablePreloading"] is True
            assert {f"frame:{f}" for f in (channels.EE_FRAME, channels.OBJECT_FRAME)} <= set(config["transforms"])
        if panel.startswith("RawMessages!"):
            assert config["topicPath"] in channels.SCHEMAS
