"""The bus log survives its writer: flushed data is readable after a kill, segments never overwrite."""

from __future__ import annotations

import shutil

import pytest

from shared import codec
from shared.buslog import (
    BusLogWriter,
    UnfinishedLog,
    finished,
    next_segment_index,
    read_run_log,
    recover_bus_log,
    segment,
    segments,
)

KEY = "tandem/karel/wheels/ticks"


def ticks(i: int) -> bytes:
    return codec.encode("karel.ticks", {"right": i, "left": -i, "ticks_per_rev": 100}, 1_000 + i)


def test_a_killed_writer_leaves_everything_up_to_its_last_flush_and_recover_makes_it_whole(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.toml").write_text("")
    w = BusLogWriter(run / "bus.mcap")
    for i in range(500):
        w.write(KEY, "karel.ticks", ticks(i), 10_000 + i, 1_000 + i)
    w.flush()
    for i in range(500, 520):                         # after the last flush: lost with the writer
        w.write(KEY, "karel.ticks", ticks(i), 10_000 + i, 1_000 + i)
    shutil.copy(run / "bus.mcap", tmp_path / "cut.mcap")   # the file as a SIGKILL leaves it
    w.close()
    shutil.copy(tmp_path / "cut.mcap", run / "bus.mcap")
    cut_bytes = (run / "bus.mcap").read_bytes()
    assert not finished(run / "bus.mcap")
    with pytest.raises(UnfinishedLog, match="tandem recover"):
        list(read_run_log(run))
    kept, original = recover_bus_log(run / "bus.mcap")
    assert kept == 500 and original.read_bytes() == cut_bytes          # the cut file kept as it was
    got = [codec.decode(p)["right"] for _, p, _, _ in read_run_log(run)]
    assert got == list(range(500))


def test_segments_are_written_in_turn_never_over_each_other_and_read_in_order(tmp_path):
    assert next_segment_index(tmp_path, "bus.mcap", "run.rrd") == 0
    for n in range(3):
        index = next_segment_index(tmp_path, "bus.mcap", "run.rrd")
        assert index == n
        w = BusLogWriter(segment(tmp_path, "bus.mcap", index))
        for i in range(10):
            w.write(KEY, "karel.ticks", ticks(10 * n + i), 10 * n + i, 10 * n + i)
        w.close()
    (tmp_path / "run-003.rrd").write_bytes(b"")        # a segment index taken by the other file is skipped too
    assert next_segment_index(tmp_path, "bus.mcap", "run.rrd") == 4
    assert [p.name for p in segments(tmp_path)] == ["bus.mcap", "bus-001.mcap", "bus-002.mcap"]
    assert [codec.decode(p)["right"] for _, p, _, _ in read_run_log(tmp_path)] == list(range(30))
    with pytest.raises(FileExistsError):
        BusLogWriter(tmp_path / "bus-001.mcap")
