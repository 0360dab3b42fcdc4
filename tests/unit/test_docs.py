from pathlib import Path

from shared.json_schema import schema_text
from shared.messages import MESSAGES
from tandem.busdoc import keys_markdown
from tandem.cli import build_parser

SCHEMAS = Path("docs/schemas")


def test_bus_reference_is_current():
    """docs/bus.md lists every key and schema: regenerate with `tandem keys --markdown > docs/bus.md`."""
    assert Path("docs/bus.md").read_text().strip() == keys_markdown().strip()


def test_shipped_json_schemas_are_current():
    """docs/schemas holds one JSON Schema per message schema: regenerate with
    `tandem keys --json-schemas docs/schemas`."""
    assert sorted(p.name for p in SCHEMAS.glob("*")) == sorted(f"{name}.json" for name in MESSAGES)
    stale = [name for name in MESSAGES if (SCHEMAS / f"{name}.json").read_text(encoding="utf-8") != schema_text(name)]
    assert not stale, f"stale schemas: {stale}"


def test_the_command_writes_what_is_shipped(tmp_path, capsys):
    args = build_parser().parse_args(["keys", "--json-schemas", str(tmp_path)])
    assert args.func(args) == 0
    written = capsys.readouterr().out.split()
    assert sorted(Path(p).name for p in written) == sorted(p.name for p in SCHEMAS.glob("*.json"))
    for p in SCHEMAS.glob("*.json"):
        assert (tmp_path / p.name).read_bytes() == p.read_bytes()


def test_the_readme_fault_table_is_the_one_make_faults_wrote():
    """The README's fault table is docs/results/faults.md's, row for row: `make faults` writes that file."""
    written = [line for line in Path("docs/results/faults.md").read_text().splitlines() if line.startswith("|")]
    readme = Path("README.md").read_text().splitlines()
    assert len(written) > 2 and all(row in readme for row in written), "copy docs/results/faults.md's table"
