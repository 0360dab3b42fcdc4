from shared.sequencer import Sequencer


def test_events_wait_for_the_other_stream_then_come_in_stamp_order():
    seq = Sequencer(["ticks", "lines"], max_wait_ns=10**9)
    seq.push("ticks", 100, "t100", now_ns=0)
    seq.push("ticks", 120, "t120", now_ns=0)
    assert seq.pop_ready(now_ns=1) == []            # no line seen at or after 100 yet
    seq.push("lines", 110, "l110", now_ns=2)
    assert [e[2] for e in seq.pop_ready(now_ns=3)] == ["t100", "l110"]
    seq.push("lines", 130, "l130", now_ns=4)
    assert [e[2] for e in seq.pop_ready(now_ns=5)] == ["t120"]   # l130 waits for a tick at 130
    assert len(seq) == 1


def test_ties_follow_the_stream_order_and_a_stalled_stream_times_out():
    seq = Sequencer(["ticks", "lines"], max_wait_ns=50)
    seq.push("lines", 100, "l", now_ns=0)
    seq.push("ticks", 100, "t", now_ns=0)
    assert [e[2] for e in seq.pop_ready(now_ns=1)] == ["t", "l"]
    seq.push("ticks", 200, "late", now_ns=10)
    assert seq.pop_ready(now_ns=40) == []
    assert [e[2] for e in seq.pop_ready(now_ns=61)] == ["late"]
    assert seq.released_by_timeout == 1


def test_a_sparse_stream_waits_for_the_gating_streams_but_never_gates():
    seq = Sequencer(["cmd", "marker", "karel"], gating=["marker", "karel"], max_wait_ns=10**9)
    seq.push("karel", 100, "k", now_ns=0)
    seq.push("marker", 90, "m", now_ns=0)
    seq.push("cmd", 95, "c", now_ns=0)
    assert [e[2] for e in seq.pop_ready(now_ns=1)] == ["m"]        # c and k wait for a marker past them
    seq.push("marker", 110, "m2", now_ns=2)
    assert [e[2] for e in seq.pop_ready(now_ns=3)] == ["c", "k"]   # m2 waits for Karel's pose at 110


def test_a_stream_that_gates_only_itself_flows_at_once_while_the_other_waits_for_it():
    """karel_ekf's "latency" ordering: ticks go at once; a frame's lines wait for the tick after them."""
    seq = Sequencer(["ticks", "lines"], gating=["ticks"], max_wait_ns=10**9)
    seq.push("lines", 150, "L", 0)
    assert seq.pop_ready(0) == []                               # no tick at or after 150 yet
    seq.push("ticks", 100, "T1", 0)
    assert seq.pop_ready(0) == [(100, "ticks", "T1")]            # a tick never waits for lines
    seq.push("ticks", 200, "T2", 0)
    assert seq.pop_ready(0) == [(150, "lines", "L"), (200, "ticks", "T2")]
