"""The README is what a newcomer reads first: keep its commands and field table true."""

import argparse
import re
from pathlib import Path

from sandbox.cli import build_parser
from sandbox.core.scene import field_docs
from sandbox.core.summary import summary_field_docs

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


def test_every_flag_of_every_command_is_in_its_row_of_the_command_table():
    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    for name, sub in commands.items():
        rows = re.findall(rf"^\| `sandbox {re.escape(name)}[ `].*$", README, re.M)
        assert rows, f"no row for sandbox {name}"
        flags = [flag for action in sub._actions if not isinstance(action, argparse._HelpAction)
                 for flag in action.option_strings if flag.startswith("--")]
        for flag in flags:
            assert any(re.search(rf"{re.escape(flag)}(?![\w-])", row) for row in rows), f"sandbox {name} {flag}"


def test_the_output_table_is_the_summary_fields_as_defined_in_code():
    table = re.search(r"^\| field \| meaning \|\n\|---\|---\|\n((?:\|.*\n)+)", README, re.M).group(1)
    assert table == "".join(f"| `{name}` | {doc} |\n" for name, doc in summary_field_docs())


def test_the_paper_is_cited_and_no_link_leaves_the_repository():
    assert "arXiv:cond-mat/0211116" in README and "Simple model for reverse buoyancy" in README
    root = Path(__file__).resolve().parent.parent
    for doc in [root / "README.md", *root.glob("docs/**/*.md")]:
        text = doc.read_text()
        assert "../shared" not in text, doc
        for target in re.findall(r"\]\(([^)#]+)\)", text):
            if not re.match(r"[a-z]+://", target):
                assert (doc.parent / target).resolve().exists(), (doc, target)
