"""Counterbalancing: Williams squares, the paper's design, balance reports."""

from collections import Counter

import pytest

from studyapp.schedule import (
    ScheduleError,
    balance_report,
    paper_schedule,
    williams_schedule,
    williams_square,
)


@pytest.mark.parametrize("n", range(2, 9))
def test_williams_square_carry_over(n):
    rows = williams_square(n)
    assert len(rows) == (n if n % 2 == 0 else 2 * n)
    for r in rows:
        assert sorted(r) == list(range(n))
    pairs = Counter((a, b) for r in rows for a, b in zip(r, r[1:], strict=False))
    expected = 1 if n % 2 == 0 else 2
    assert set(pairs) == {(a, b) for a in range(n) for b in range(n) if a != b}
    assert set(pairs.values()) == {expected}
    # every symbol equally often in every column
    for col in range(n):
        counts = Counter(r[col] for r in rows)
        assert set(counts.values()) == {len(rows) // n}


def test_williams_square_hand_computed():
    assert williams_square(4) == [[0, 1, 3, 2], [1, 2, 0, 3], [2, 3, 1, 0], [3, 0, 2, 1]]
    assert williams_square(3)[:3] == [[0, 1, 2], [1, 2, 0], [2, 0, 1]]
    assert williams_square(3)[3:] == [[2, 1, 0], [0, 2, 1], [1, 0, 2]]
    assert williams_square(1) == [[0]]
    with pytest.raises(ScheduleError):
        williams_square(0)


def test_paper_schedule_shape():
    s = paper_schedule(session_index=0, seed=7)
    assert len(s.blocks) == 4
    assert len(s.trials) == 12
    assert [t.index for t in s.trials] == list(range(12))
    assert set(s.codes) == {"edge-mpc", "crowdattn-rl"}
    assert sorted(s.codes.values()) == ["A", "B"]
    # each scenario runs both conditions in consecutive blocks
    assert [b.scenario for b in s.blocks][0] == [b.scenario for b in s.blocks][1]
    for scen, order in s.orders.items():
        assert sorted(order) == sorted(["edge-mpc", "crowdattn-rl"]), scen
    for b in s.blocks:
        assert all(t.code == s.codes[b.condition] for t in b.trials)


def test_paper_positions_rotate():
    s = paper_schedule(session_index=3, seed=11)
    for b in s.blocks:
        # each group takes each position exactly once per block
        for g in range(3):
            assert sorted(t.positions[g] for t in b.trials) == [0, 1, 2]
        # each trial is a permutation (one group per position)
        for t in b.trials:
            assert sorted(t.positions) == [0, 1, 2]
            assert t.positions[t.group_at(2)] == 2
        # after each trial every group moves one position on
        for prev, nxt in zip(b.trials, b.trials[1:], strict=False):
            assert all((p + 1) % 3 == q for p, q in zip(prev.positions, nxt.positions, strict=True))


def test_paper_between_sessions_flip():
    s0 = paper_schedule(session_index=0, seed=5, flip="between_sessions")
    s1 = paper_schedule(session_index=1, seed=5, flip="between_sessions")
    s2 = paper_schedule(session_index=2, seed=5, flip="between_sessions")
    o0 = set(s0.orders.values())
    o1 = set(s1.orders.values())
    assert len(o0) == 1 and len(o1) == 1  # same order in both scenarios of a session
    (a,) = o0
    (b,) = o1
    assert b == a[::-1]
    assert set(s2.orders.values()) == o0
    # codes are study-level: the same in every session
    assert s0.codes == s1.codes == s2.codes
    report = balance_report([*s0.orders.values(), *s1.orders.values()])
    assert report.balanced
    assert report.first_counts == {"crowdattn-rl": 2, "edge-mpc": 2}


def test_paper_within_session_flip():
    s0 = paper_schedule(session_index=0, seed=5, flip="within_session")
    s1 = paper_schedule(session_index=1, seed=5, flip="within_session")
    assert s0.orders["flow"] == s0.orders["cross"][::-1]
    assert balance_report(s0.orders.values()).balanced
    # across two sessions every scenario sees both orders
    for sc in ("cross", "flow"):
        assert s0.orders[sc] == s1.orders[sc][::-1]


def test_reproducible_and_seed_dependent():
    a = paper_schedule(session_index=2, seed=123)
    b = paper_schedule(session_index=2, seed=123)
    assert a == b
    assert a.to_dict() == b.to_dict()
    dicts = {str(paper_schedule(session_index=2, seed=s).to_dict()["blocks"]) for s in range(8)}
    assert len(dicts) > 1
    # the same seed gives different position draws in different sessions
    c = paper_schedule(session_index=4, seed=123)
    assert [t.positions for t in a.trials] != [t.positions for t in c.trials]


def test_paper_schedule_errors():
    with pytest.raises(ScheduleError, match="exactly 2"):
        paper_schedule(session_index=0, seed=1, conditions=("a", "b", "c"))
    with pytest.raises(ScheduleError, match="flip"):
        paper_schedule(session_index=0, seed=1, flip="sometimes")  # type: ignore[arg-type]
    with pytest.raises(ScheduleError, match="duplicate"):
        paper_schedule(session_index=0, seed=1, scenarios=("cross", "cross"))
    with pytest.raises(ScheduleError, match="trials_per_block"):
        paper_schedule(session_index=0, seed=1, trials_per_block=0)


def test_williams_schedule_balances_over_rows():
    conds = ("a", "b", "c", "d")
    orders = [
        williams_schedule(session_index=i, conditions=conds, seed=9).orders["default"]
        for i in range(4)
    ]
    assert len(set(orders)) == 4
    rep = balance_report(orders)
    assert rep.balanced
    assert set(rep.pair_counts.values()) == {1}
    partial = balance_report(orders[:3])
    assert not partial.balanced
    assert partial.sessions_to_balance == 1
    # odd number of conditions: 2n rows
    conds3 = ("x", "y", "z")
    orders3 = [
        williams_schedule(session_index=i, conditions=conds3, seed=9).orders["default"]
        for i in range(6)
    ]
    assert balance_report(orders3).balanced
    assert williams_schedule(session_index=6, conditions=conds3, seed=9).orders == (
        williams_schedule(session_index=0, conditions=conds3, seed=9).orders
    )


def test_balance_report_counts():
    rep = balance_report([("A", "B"), ("A", "B"), ("B", "A")])
    assert rep.position_counts == {"A": [2, 1], "B": [1, 2]}
    assert rep.pair_counts == {("A", "B"): 2, ("B", "A"): 1}
    assert not rep.balanced
    assert rep.sessions_to_balance == 1
    # one paper session, same order in both scenarios: one more session (2 runs) flips it
    assert balance_report([("A", "B"), ("A", "B")]).sessions_to_balance == 2
    assert balance_report([("A", "B"), ("B", "A")]).sessions_to_balance == 0
    assert balance_report([]).balanced
    with pytest.raises(ScheduleError, match="ordering"):
        balance_report([("A", "B"), ("A", "C")])
