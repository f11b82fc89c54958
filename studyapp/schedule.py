"""Counterbalanced trial schedules for the field study (pure: no database, no I/O).

The paper's protocol (REFERENCE.md section 5): 6 participants in 3 groups of 2; two scenarios
(Cross, Flow); per scenario the order of the two planners (edge-mpc, crowdattn-rl) is
counterbalanced; each planner runs 3 trials per scenario (one *block*); after each trial the
three groups switch starting positions, so each group stands once at each position per block;
after a block every participant rates naturalness and comfort (1-7).

Vocabulary
----------
block
    The consecutive trials of one (scenario, condition) pair, followed by one rating screen.
condition
    A planner name (``"edge-mpc"``); participants only ever see its blind ``code`` ("A"/"B").
positions
    ``TrialSlot.positions[g]`` is the starting position index of group ``g`` (0-based) in that
    trial; ``Schedule.position_labels[scenario][p]`` names position ``p``.

Everything is reproducible from ``seed`` (a study-level integer): the same
``(seed, session_index)`` always gives the same schedule. Randomness comes from
``np.random.default_rng`` generators built here from the seed, never from global state.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from studyapp.errors import ScheduleError

__all__ = [
    "PAPER_CONDITIONS",
    "PAPER_SCENARIOS",
    "SCENARIO_POSITIONS",
    "BalanceReport",
    "Block",
    "Schedule",
    "ScheduleError",
    "TrialSlot",
    "balance_report",
    "paper_schedule",
    "williams_schedule",
    "williams_square",
]

PAPER_SCENARIOS: tuple[str, ...] = ("cross", "flow")
PAPER_CONDITIONS: tuple[str, ...] = ("edge-mpc", "crowdattn-rl")

#: Starting positions per scenario, as named on the run sheet. Cross: two groups cross the
#: robot's path from one side, one group from the other. Flow: the robot follows one group
#: while two groups come towards it. Looked up case-insensitively; others get "P1", "P2", ...
SCENARIO_POSITIONS: Mapping[str, tuple[str, ...]] = {
    "cross": ("left, front", "left, back", "right"),
    "flow": ("ahead (walking away)", "oncoming, left", "oncoming, right"),
}

FlipMode = Literal["between_sessions", "within_session"]
Design = Literal["paper", "williams"]


@dataclass(frozen=True)
class TrialSlot:
    """One trial of a session.

    ``index`` counts trials in the session (0-based); ``trial_in_block`` within its block.
    ``positions[g]`` is the starting position index of group ``g``.
    """

    index: int
    block_index: int
    trial_in_block: int
    scenario: str
    condition: str
    code: str
    positions: tuple[int, ...]

    def group_at(self, position: int) -> int:
        """The group (0-based) standing at starting position ``position``."""
        return self.positions.index(position)


@dataclass(frozen=True)
class Block:
    """The trials of one (scenario, condition) pair; a rating screen follows it."""

    index: int
    scenario: str
    condition: str
    code: str
    trials: tuple[TrialSlot, ...]


@dataclass(frozen=True)
class Schedule:
    """A session's blocks in run order.

    ``codes`` maps each condition to its blind code ("A", "B", ...); ``orders`` gives, per
    scenario, the condition order used (what ``balance_report`` counts).
    """

    design: Design
    session_index: int
    seed: int
    flip: str
    scenarios: tuple[str, ...]
    conditions: tuple[str, ...]
    n_groups: int
    trials_per_block: int
    codes: Mapping[str, str]
    blocks: tuple[Block, ...]
    position_labels: Mapping[str, tuple[str, ...]] = field(default_factory=dict)

    @property
    def trials(self) -> tuple[TrialSlot, ...]:
        """All trials in run order."""
        return tuple(t for b in self.blocks for t in b.trials)

    @property
    def orders(self) -> dict[str, tuple[str, ...]]:
        """Per scenario, the conditions in the order they run."""
        out: dict[str, list[str]] = {}
        for b in self.blocks:
            out.setdefault(b.scenario, []).append(b.condition)
        return {k: tuple(v) for k, v in out.items()}

    def to_dict(self) -> dict[str, object]:
        """A JSON-ready dict (lists, str and int only) of the whole schedule."""
        return {
            "design": self.design,
            "session_index": self.session_index,
            "seed": self.seed,
            "flip": self.flip,
            "scenarios": list(self.scenarios),
            "conditions": list(self.conditions),
            "n_groups": self.n_groups,
            "trials_per_block": self.trials_per_block,
            "codes": dict(self.codes),
            "position_labels": {k: list(v) for k, v in self.position_labels.items()},
            "blocks": [
                {
                    "index": b.index,
                    "scenario": b.scenario,
                    "condition": b.condition,
                    "code": b.code,
                    "trials": [
                        {
                            "index": t.index,
                            "trial_in_block": t.trial_in_block,
                            "positions": list(t.positions),
                        }
                        for t in b.trials
                    ],
                }
                for b in self.blocks
            ],
        }


def williams_square(n: int) -> list[list[int]]:
    """Balanced Latin square (Williams design) on symbols ``0..n-1``.

    Even ``n``: ``n`` rows; every ordered adjacent pair ``(a, b)``, ``a != b``, appears exactly
    once across the rows. Odd ``n``: ``2n`` rows (the square followed by its rows reversed),
    every ordered adjacent pair appears exactly twice. In both cases every symbol appears
    equally often in every column.

    Construction: first row ``0, 1, n-1, 2, n-2, ...``; row ``i`` adds ``i`` modulo ``n``.
    """
    if n < 1:
        raise ScheduleError(f"williams_square needs n >= 1, got {n}")
    first = [0]
    lo, hi = 1, n - 1
    take_lo = True
    while len(first) < n:
        if take_lo:
            first.append(lo)
            lo += 1
        else:
            first.append(hi)
            hi -= 1
        take_lo = not take_lo
    rows = [[(s + i) % n for s in first] for i in range(n)]
    if n % 2 == 1 and n > 1:
        rows += [list(reversed(r)) for r in rows]
    return rows


def _check_names(kind: str, names: Sequence[str]) -> tuple[str, ...]:
    names = tuple(names)
    if not names:
        raise ScheduleError(f"{kind}: at least one is needed")
    if len(set(names)) != len(names):
        raise ScheduleError(f"{kind}: duplicate names in {names!r}")
    return names


def _check_counts(trials_per_block: int, n_groups: int, session_index: int) -> None:
    if trials_per_block < 1:
        raise ScheduleError(f"trials_per_block must be >= 1, got {trials_per_block}")
    if n_groups < 1:
        raise ScheduleError(f"n_groups must be >= 1, got {n_groups}")
    if session_index < 0:
        raise ScheduleError(f"session_index must be >= 0, got {session_index}")


def _codes(conditions: tuple[str, ...], rng: np.random.Generator) -> dict[str, str]:
    """Blind codes A, B, ... assigned to the conditions in a seed-decided order."""
    perm = rng.permutation(len(conditions))
    return {conditions[int(p)]: chr(ord("A") + i) for i, p in enumerate(perm)}


def _session_draws(
    seed: int, session_index: int, scenarios: tuple[str, ...]
) -> tuple[np.random.Generator, list[str]]:
    """The session's generator (from ``(seed, session_index)``) and its scenario order; the
    same generator then draws each block's initial positions in :func:`_build`."""
    rng = np.random.default_rng([seed, session_index])
    return rng, [scenarios[int(i)] for i in rng.permutation(len(scenarios))]


def _labels(scenarios: tuple[str, ...], n_groups: int) -> dict[str, tuple[str, ...]]:
    out = {}
    for s in scenarios:
        known = SCENARIO_POSITIONS.get(s.lower())
        out[s] = known if known and len(known) == n_groups else tuple(
            f"P{i + 1}" for i in range(n_groups)
        )
    return out


@dataclass(frozen=True)
class _Request:
    """What both designs are asked for, checked: the session, the seed, the names and the
    counts (the fields of the same names of :class:`Schedule`)."""

    session_index: int
    seed: int
    conditions: tuple[str, ...]
    n_groups: int
    trials_per_block: int

    def __post_init__(self) -> None:
        _check_counts(self.trials_per_block, self.n_groups, self.session_index)


def _build(
    request: _Request,
    *,
    design: Design,
    flip: str,
    scenarios: tuple[str, ...],
    codes: dict[str, str],
    block_order: list[tuple[str, str]],
    session_rng: np.random.Generator,
) -> Schedule:
    """Lay out the trials of ``request`` in ``block_order``: groups rotate one position after
    every trial.

    Within each block the initial assignment is a seed-drawn permutation ``p`` and trial ``t``
    puts group ``g`` at position ``(p[g] + t) % n_groups``, so with
    ``trials_per_block == n_groups`` each group takes each position exactly once per block.
    """
    n_groups, trials_per_block = request.n_groups, request.trials_per_block
    blocks = []
    index = 0
    for b_i, (scenario, condition) in enumerate(block_order):
        start = session_rng.permutation(n_groups)
        trials = []
        for t in range(trials_per_block):
            positions = tuple(int((start[g] + t) % n_groups) for g in range(n_groups))
            trials.append(
                TrialSlot(
                    index=index,
                    block_index=b_i,
                    trial_in_block=t,
                    scenario=scenario,
                    condition=condition,
                    code=codes[condition],
                    positions=positions,
                )
            )
            index += 1
        blocks.append(
            Block(
                index=b_i,
                scenario=scenario,
                condition=condition,
                code=codes[condition],
                trials=tuple(trials),
            )
        )
    return Schedule(
        design=design,
        session_index=request.session_index,
        seed=request.seed,
        flip=flip,
        scenarios=scenarios,
        conditions=request.conditions,
        n_groups=n_groups,
        trials_per_block=trials_per_block,
        codes=codes,
        blocks=tuple(blocks),
        position_labels=_labels(scenarios, n_groups),
    )


def paper_schedule(
    *,
    session_index: int,
    scenarios: Sequence[str] = PAPER_SCENARIOS,
    conditions: Sequence[str] = PAPER_CONDITIONS,
    trials_per_block: int = 3,
    n_groups: int = 3,
    seed: int,
    flip: FlipMode = "within_session",
) -> Schedule:
    """The paper's design: two planners, counterbalanced within each scenario.

    All groups of a session walk together, so inside one session every participant meets the
    planners in the same order; balance comes from the scenarios and from the sessions.

    The study seed decides the base planner order ``o``, the blind codes and the scenarios'
    base order ``S`` (the same for every session of the study). Session ``i`` runs the
    scenarios in ``S`` rotated by ``i`` (two scenarios: the first scenario alternates from
    session to session) and takes the planner order ``o_i = o`` for ``i // len(S)`` even, its
    reverse otherwise.

    ``flip="within_session"`` (default): the k-th scenario run in the session gets ``o_i`` for
    even k and its reverse for odd k (Cross A->B then Flow B->A: A B B A), so one session of
    two scenarios is already balanced (each planner once first, once second; A->B and B->A
    once each). Over two sessions each scenario sees both orders; over four the session's
    first planner is balanced as well.

    ``flip="between_sessions"``: every scenario of session ``i`` uses the planner order
    ``o`` for even ``i`` and its reverse for odd ``i``: balanced only over an even number of
    sessions (one session alone runs the same planner first in every scenario).

    ``(seed, session_index)`` decides the groups' initial positions in each block.
    """
    scenarios_t = _check_names("scenarios", scenarios)
    conditions_t = _check_names("conditions", conditions)
    if len(conditions_t) != 2:
        raise ScheduleError(
            f"paper_schedule counterbalances exactly 2 conditions, got {len(conditions_t)}; "
            "use williams_schedule for more"
        )
    if flip not in ("between_sessions", "within_session"):
        raise ScheduleError(
            f"flip must be 'between_sessions' or 'within_session', got {flip!r}"
        )
    request = _Request(session_index, seed, conditions_t, n_groups, trials_per_block)

    study_rng = np.random.default_rng(seed)
    base = list(conditions_t)
    if study_rng.integers(2):
        base.reverse()
    codes = _codes(conditions_t, study_rng)
    listed = [scenarios_t[int(i)] for i in study_rng.permutation(len(scenarios_t))]
    n_s = len(listed)
    rot = session_index % n_s
    scen_order = listed[rot:] + listed[:rot]

    block_order: list[tuple[str, str]] = []
    for k, scenario in enumerate(scen_order):
        if flip == "within_session":
            reverse = (session_index // n_s + k) % 2 == 1
        else:
            reverse = session_index % 2 == 1
        block_order += [(scenario, c) for c in (base[::-1] if reverse else base)]

    return _build(
        request,
        design="paper",
        flip=flip,
        scenarios=tuple(scen_order),
        codes=codes,
        block_order=block_order,
        session_rng=np.random.default_rng([seed, session_index]),
    )


def williams_schedule(
    *,
    session_index: int,
    conditions: Sequence[str],
    scenarios: Sequence[str] = ("default",),
    trials_per_block: int = 3,
    n_groups: int = 3,
    seed: int,
) -> Schedule:
    """Any number of conditions, ordered by a Williams square row per session.

    The study seed shuffles which condition each square symbol stands for (and the blind
    codes); session ``i`` uses row ``i % len(rows)`` for every scenario, so after
    ``len(rows)`` sessions first-order carry-over is balanced. ``(seed, session_index)``
    decides the scenario order and the groups' initial positions.
    """
    scenarios_t = _check_names("scenarios", scenarios)
    conditions_t = _check_names("conditions", conditions)
    request = _Request(session_index, seed, conditions_t, n_groups, trials_per_block)

    study_rng = np.random.default_rng(seed)
    symbol_to_condition = [conditions_t[int(i)] for i in study_rng.permutation(len(conditions_t))]
    codes = _codes(conditions_t, study_rng)
    rows = williams_square(len(conditions_t))
    row = rows[session_index % len(rows)]
    order = [symbol_to_condition[s] for s in row]

    session_rng, scen_order = _session_draws(seed, session_index, scenarios_t)
    block_order = [(s, c) for s in scen_order for c in order]
    return _build(
        request,
        design="williams",
        flip="williams_row",
        scenarios=tuple(scen_order),
        codes=codes,
        block_order=block_order,
        session_rng=session_rng,
    )


@dataclass(frozen=True)
class BalanceReport:
    """How balanced the condition orders used so far are.

    ``position_counts[condition][k]``: how many sequences ran ``condition`` ``k``-th.
    ``pair_counts[(a, b)]``: how many times ``b`` directly followed ``a``.
    ``balanced``: every condition equally often at every position, and every ordered pair of
    distinct conditions equally often (vacuously true with no sequences).
    ``sessions_to_balance``: the fewest further sequences (one per session x scenario) that
    can restore balance (0 when balanced), a lower bound that Williams rows reach.
    """

    n_sequences: int
    conditions: tuple[str, ...]
    position_counts: dict[str, list[int]]
    pair_counts: dict[tuple[str, str], int]
    balanced: bool
    sessions_to_balance: int

    @property
    def first_counts(self) -> dict[str, int]:
        """How many sequences started with each condition."""
        return {c: counts[0] if counts else 0 for c, counts in self.position_counts.items()}


def balance_report(rows_used: Iterable[Sequence[str]]) -> BalanceReport:
    """Count positions and ordered adjacent pairs over condition orders already run.

    ``rows_used``: one sequence of condition names per (session, scenario), e.g. the values of
    ``Schedule.orders`` for every session started so far. All sequences must be orderings of
    the same set of conditions.
    """
    seqs = [tuple(r) for r in rows_used]
    if not seqs:
        return BalanceReport(0, (), {}, {}, True, 0)
    conditions = tuple(sorted(set(seqs[0])))
    n = len(conditions)
    for s in seqs:
        if len(s) != n or set(s) != set(conditions):
            raise ScheduleError(
                f"balance_report: sequence {s!r} is not an ordering of {conditions!r}"
            )
    pos = {c: [0] * n for c in conditions}
    pairs: Counter[tuple[str, str]] = Counter()
    for s in seqs:
        for k, c in enumerate(s):
            pos[c][k] += 1
        for a, b in zip(s, s[1:], strict=False):
            pairs[(a, b)] += 1
    all_pairs = {(a, b): pairs.get((a, b), 0) for a in conditions for b in conditions if a != b}
    pos_values = {v for counts in pos.values() for v in counts}
    balanced = len(pos_values) <= 1 and len(set(all_pairs.values())) <= 1
    # Each further sequence adds one count at every position and n - 1 ordered pairs, so
    # reaching equal counts needs at least n * max(count) - N more sequences (for positions
    # and for pairs alike); Williams rows (or AB/BA for two conditions) achieve it.
    top_pos = max(c for counts in pos.values() for c in counts)
    top_pair = max(all_pairs.values(), default=0)
    to_balance = 0 if balanced else max(n * top_pos - len(seqs), n * top_pair - len(seqs))
    return BalanceReport(
        n_sequences=len(seqs),
        conditions=conditions,
        position_counts=pos,
        pair_counts=all_pairs,
        balanced=balanced,
        sessions_to_balance=to_balance,
    )
