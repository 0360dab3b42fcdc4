from pathlib import Path

from tandem.cli import keys_markdown


def test_bus_reference_is_current():
    """docs/bus.md lists every key and schema: regenerate with `tandem keys --markdown`."""
    assert Path("docs/bus.md").read_text().strip() == keys_markdown().strip()
