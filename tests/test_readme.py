"""The README's record layout table is the wire contract's schema, field for field."""

import re
from pathlib import Path

from autopilot.wire import schema

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def _row(topic: str, entry: dict) -> str:
    fields = ", ".join(
        f"`{f['name']}" + (f"[{f['count']}]" if f["count"] > 1 else "") + "` "
        + f["type"].replace("|", "\\|")
        for f in entry["fields"]
    )
    return f"| `{topic}` | {entry['size']} | {fields} |"


def test_readme_lists_every_record_layout_as_the_schema_says() -> None:
    doc = schema()
    assert f"(record version {doc['version']})" in README
    for topic, entry in doc["topics"].items():
        assert _row(topic, entry) in README, topic


def test_readme_commands_table_is_the_cli() -> None:
    from gcs_scripts.cli import SUBCOMMANDS

    section = README.split("## Commands", 1)[1].split("\n## ", 1)[0]
    listed = re.findall(r"^\| `morphquad ([\w-]+)", section, re.M)
    assert sorted(listed) == sorted(SUBCOMMANDS), "README § Commands against gcs_scripts/cli.py"
