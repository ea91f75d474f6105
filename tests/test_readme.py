"""The README is what a newcomer reads first: keep its commands and field table true."""

import re
from pathlib import Path

from sandbox.core.scene import field_docs

README = (Path(__file__).resolve().parent.parent / "README.md").read_text()


def test_quickstart_holds_exactly_two_commands_and_ci_runs_the_second():
    block = re.search(r"^## Quickstart\s*$.*?^```[a-z]*\n(.*?)^```", README, re.S | re.M).group(1)
    commands = [line for line in block.splitlines() if line.strip() and not line.startswith("#")]
    assert len(commands) == 2
    assert "sandbox run reverse_buoyancy_heavy" in commands[0]
    ci = (Path(__file__).resolve().parent.parent / ".ci" / "run").read_text()
    assert commands[1] in ci


def test_every_scene_field_is_documented_with_its_default():
    for name, default, _ in field_docs():
        assert re.search(rf"^\| `{re.escape(name)}` \| {re.escape(default)} \|", README, re.M), name
