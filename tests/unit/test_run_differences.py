"""shared.compare.run_differences: two runs' bus logs, key by key, payload by payload."""

from __future__ import annotations

from shared import codec
from shared.buslog import BUS_LOG, BusLogWriter
from shared.compare import run_differences


def write_run(folder, messages) -> None:
    folder.mkdir()
    log = BusLogWriter(folder / BUS_LOG)
    for key, schema, body, stamp in messages:
        log.write(key, schema, codec.encode(schema, body, stamp), stamp, stamp)
    log.close()


STATUS = {"state": "running", "fields": {"n": 1}}


def messages(**changes):
    base = [("tandem/service/vision/status", "status", STATUS, 10),
            ("tandem/service/launcher/status", "status", {"state": "running", "fields": {"pid": 1}}, 10),
            ("tandem/test/plan", "status", {"state": "ok", "fields": {}}, 20)]
    return [changes.get(m[0], m) for m in base]


def test_the_same_messages_are_no_difference_and_the_wall_clock_keys_are_not_compared(tmp_path):
    write_run(tmp_path / "a", messages())
    write_run(tmp_path / "b", messages(**{"tandem/service/launcher/status": (
        "tandem/service/launcher/status", "status", {"state": "running", "fields": {"pid": 2}}, 99)}))
    assert run_differences(tmp_path / "a", tmp_path / "b") == {}


def test_a_changed_field_a_changed_stamp_and_a_missing_message_are_each_named(tmp_path):
    write_run(tmp_path / "a", messages())
    write_run(tmp_path / "b", [
        ("tandem/service/vision/status", "status", {"state": "running", "fields": {"n": 2}}, 10),
        ("tandem/test/plan", "status", {"state": "ok", "fields": {}}, 21)])
    write_run(tmp_path / "c", messages()[:2])
    assert run_differences(tmp_path / "a", tmp_path / "b") == {
        "tandem/service/vision/status": "message 1 of 1 differs", "tandem/test/plan": "message 1 of 1 differs"}
    assert run_differences(tmp_path / "a", tmp_path / "c") == {"tandem/test/plan": "1 messages vs 0"}


def test_a_plans_compute_time_is_not_compared_its_steps_are(tmp_path):
    plan = "tandem/plan"
    write_run(tmp_path / "a", [(plan, "status", {"state": "ok", "fields": {}, "seconds": 0.8}, 5)])
    write_run(tmp_path / "b", [(plan, "status", {"state": "ok", "fields": {}, "seconds": 2.1}, 5)])
    write_run(tmp_path / "c", [(plan, "status", {"state": "no path", "fields": {}, "seconds": 0.8}, 5)])
    assert run_differences(tmp_path / "a", tmp_path / "b") == {}
    assert run_differences(tmp_path / "a", tmp_path / "c") == {plan: "message 1 of 1 differs"}


def test_tandem_diff_says_same_or_names_each_key_and_exits_1(tmp_path, capsys):
    from tandem.cli import main

    write_run(tmp_path / "a", messages())
    write_run(tmp_path / "b", messages())
    write_run(tmp_path / "c", messages()[:2])
    assert main(["diff", str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    assert "the same run" in capsys.readouterr().out
    assert main(["diff", str(tmp_path / "a"), str(tmp_path / "c")]) == 1
    assert capsys.readouterr().out.splitlines() == ["tandem/test/plan: 1 messages vs 0", "1 key(s) differ"]
    assert main(["diff", str(tmp_path / "a"), str(tmp_path / "nothing")]) == 2
    assert "not a run folder" in capsys.readouterr().err
