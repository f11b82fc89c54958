"""One context dataclass per HTML page (what each template may use, and nothing else).

Every page renders ``templates/<Page.template>`` with ``{"page": <instance>}``; the console
pages also get ``user`` and ``csrf_token`` through :class:`ConsoleContext`. Tests check that
each page shows what its dataclass documents (tests/studyapp/test_web_pages.py).

Participant identity: only pseudonymous ``code`` strings appear here, never names.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from markupsafe import Markup


@dataclass(frozen=True, kw_only=True)
class ConsoleContext:
    """Shared by every console page: the logged-in experimenter and the form CSRF token.

    :func:`studyapp.web.render.render` adds ``can`` (what the user may do on the study the
    request names: the same decision as the server's 403s) and ``account_role``; templates
    show write forms only where ``can`` allows."""

    user: str
    csrf_token: str
    flash: str | None = None


# --------------------------------------------------------------------------- login
@dataclass(frozen=True, kw_only=True)
class LoginPage:
    """``login.html``: username/password form; ``error`` after a failed or throttled try."""

    template: ClassVar[str] = "login.html"
    csrf_token: str
    next_url: str = "/console"
    username: str = ""
    error: str | None = None


# --------------------------------------------------------------------------- dashboard
@dataclass(frozen=True, kw_only=True)
class StudyRow:
    """One study on the dashboard (its latest version)."""

    id: int
    key: str
    name: str
    version: int
    n_participants: int
    n_sessions: int
    complete: bool
    status_label: str = "in progress"


@dataclass(frozen=True, kw_only=True)
class DashboardPage(ConsoleContext):
    """``console/dashboard.html``: the studies, with a link to create one."""

    template: ClassVar[str] = "console/dashboard.html"
    studies: list[StudyRow]


# --------------------------------------------------------------------------- study form
@dataclass(frozen=True, kw_only=True)
class StudyFormValues:
    """The study form's fields as strings/ints (lists comma-separated); a new study's form is
    prefilled from :func:`studyapp.models.paper_protocol`."""

    name: str = ""
    description: str = ""
    scenarios: str = "cross, flow"
    conditions: str = "edge-mpc, crowdattn-rl"
    trials_per_block: int = 3
    n_groups: int = 3
    group_size: int = 2
    counterbalancing: str = "paper"
    flip: str = "within_session"
    seed: int = 0
    sessions_planned: int = 1
    demographics: str = ""
    reason: str = ""


@dataclass(frozen=True, kw_only=True)
class StudyFormPage(ConsoleContext):
    """``console/study_form.html``: create (``study_id`` None) or edit a study.

    ``errors`` maps a field name to its message (shown next to the field).
    """

    template: ClassVar[str] = "console/study_form.html"
    study_id: int | None
    action_url: str
    values: StudyFormValues
    errors: dict[str, str] = field(default_factory=dict)


# --------------------------------------------------------------------------- study page
@dataclass(frozen=True, kw_only=True)
class ParticipantRow:
    id: int
    code: str
    consent_version: str
    withdrawn: bool
    data_deleted: bool
    url: str


@dataclass(frozen=True, kw_only=True)
class SessionRow:
    id: int
    session_date: str
    status: str
    cb_row: int
    trials_marked: int
    trials_total: int
    ratings_in: int
    ratings_expected: int
    url: str


@dataclass(frozen=True, kw_only=True)
class BalanceView:
    """The balance so far over the (session, scenario) planner orders of counted sessions.

    ``cells``: (block position 1-based, condition, how many orders ran it there);
    ``balanced`` is True when every condition came equally often at every position and every
    ordered pair equally often; ``note`` says how many sessions would restore balance.
    """

    n_sessions: int
    cells: list[tuple[int, str, int]]
    balanced: bool
    note: str = ""


@dataclass(frozen=True, kw_only=True)
class StudyStatusView:
    """``complete`` when every trial of every session is marked and all ratings are in;
    ``unbalanced`` says what the planner-order balance lacks ("" when balanced). ``label``:
    "study complete" only for a complete, balanced study; "complete, unbalanced: ..." when
    the balance lacks something; else "in progress"."""

    trials_marked: int
    trials_total: int
    ratings_in: int
    ratings_expected: int
    complete: bool
    unbalanced: str = ""

    @property
    def label(self) -> str:
        if not self.complete:
            return "in progress"
        return f"complete, unbalanced: {self.unbalanced}" if self.unbalanced else "study complete"


@dataclass(frozen=True, kw_only=True)
class ExportLink:
    label: str
    url: str


@dataclass(frozen=True, kw_only=True)
class MemberRow:
    """One member of a study: account, username, their role in the study."""

    experimenter_id: int
    username: str
    role: str


@dataclass(frozen=True, kw_only=True)
class StudyPage(ConsoleContext):
    """``console/study.html``: protocol summary, participants, sessions, balance, status,
    exports, the members, and the register-participant form (``consent_version``
    prefilled). Write forms show only where the template's ``can`` allows (see
    :func:`studyapp.web.render.render`): register and the protocol/session links with
    ``can.write``, the member forms with ``can.manage`` (``candidates``: (id, username) of
    active accounts not yet members, for the add form)."""

    template: ClassVar[str] = "console/study.html"
    study_id: int
    name: str
    version: int
    protocol_summary: list[tuple[str, str]]
    consent_version: str
    participants: list[ParticipantRow]
    sessions: list[SessionRow]
    balance: BalanceView
    status: StudyStatusView
    exports: list[ExportLink]
    errors: dict[str, str] = field(default_factory=dict)
    #: the register form: the study's demographic questions as (key, label, choices), and a
    #: fresh key per rendered form (a resent form adds no participant)
    demographics: list[tuple[str, str, list[str]]] = field(default_factory=list)
    registration_key: str = ""
    members: list[MemberRow] = field(default_factory=list)
    candidates: list[tuple[int, str]] = field(default_factory=list)
    study_roles: tuple[str, ...] = ("owner", "experimenter", "observer")


# --------------------------------------------------------------------------- accounts
@dataclass(frozen=True, kw_only=True)
class AccountRow:
    """One account on the accounts page; ``last_login``: ISO time of its newest login
    session, "" for never; ``failed_logins``: failed logins stored for its throttling,
    ``locked_min``: minutes left of its account-wide lock (0: none; an Unlock form is shown
    while ``failed_logins``)."""

    id: int
    username: str
    role: str
    active: bool
    last_login: str
    failed_logins: int = 0
    locked_min: int = 0


@dataclass(frozen=True, kw_only=True)
class AccountsPage(ConsoleContext):
    """``console/accounts.html`` (admins): every account with role, active flag and last
    login; per account a role form and a deactivate/reactivate form; the new-account form
    (``errors`` by field, ``values`` typed back after an error)."""

    template: ClassVar[str] = "console/accounts.html"
    accounts: list[AccountRow]
    roles: tuple[str, ...] = ("admin", "experimenter", "observer")
    errors: dict[str, str] = field(default_factory=dict)
    values: dict[str, str] = field(default_factory=dict)


# --------------------------------------------------------------------------- participant
@dataclass(frozen=True, kw_only=True)
class ParticipantPage(ConsoleContext):
    """``console/participant.html``: a participant's code, consent, status, the rating link
    and its QR code (inline SVG; only when a token is at hand: right after registration or
    after issuing a new link), and the withdraw form (mode keep/delete, reason required)."""

    template: ClassVar[str] = "console/participant.html"
    study_id: int
    participant_id: int
    code: str
    consent_version: str
    consented_at: str
    withdrawn: bool
    data_deleted: bool
    ratings_in: int
    rating_url: str | None = None
    qr_svg: Markup | None = None
    errors: dict[str, str] = field(default_factory=dict)


# --------------------------------------------------------------------------- sessions
@dataclass(frozen=True, kw_only=True)
class SessionNewPage(ConsoleContext):
    """``console/session_new.html``: pick the date and form ``n_groups`` groups of
    ``group_size`` from the study's active participants not yet in a session
    (``participants``: (id, code)). ``assignment`` (participant id -> group index) preselects
    the groups; without one, the first ``n_groups * group_size`` fill the groups in order.
    ``balance_warning``: what stays unbalanced if this session and the rest of the planned
    ones run (:func:`studyapp.services.design.start_warning`); starting then needs the
    ``start_unbalanced`` box ticked."""

    template: ClassVar[str] = "console/session_new.html"
    study_id: int
    study_name: str
    n_groups: int
    group_size: int
    participants: list[tuple[int, str]]
    session_date: str
    assignment: dict[int, int] = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)
    balance_warning: str | None = None


@dataclass(frozen=True, kw_only=True)
class PositionCell:
    """Who stands where in one trial: ``label`` of the starting position, group label and
    the group members' codes."""

    label: str
    group: str
    codes: list[str]


@dataclass(frozen=True, kw_only=True)
class RunSheetRow:
    """One trial on the run sheet. ``condition`` is None on the participant-facing (blind)
    view: only the neutral ``code`` ("A"/"B") is shown there."""

    trial_id: int
    seq: int
    block_order: int
    scenario: str
    code: str
    condition: str | None
    repetition: int
    status: str
    outcome: str | None
    notes: str
    positions: list[PositionCell]

    @property
    def marked(self) -> bool:
        return self.status in ("completed", "aborted")

    @property
    def rerunnable(self) -> bool:
        """Aborted or interrupted: Re-run starts a new attempt (the earlier one is kept)."""
        return self.status in ("aborted", "interrupted")


@dataclass(frozen=True, kw_only=True)
class ProgressCell:
    block_order: int
    label: str
    rated: bool
    open: bool


@dataclass(frozen=True, kw_only=True)
class ProgressRow:
    code: str
    cells: list[ProgressCell]


@dataclass(frozen=True, kw_only=True)
class ProgressView:
    """``console/_progress.html``: ratings per participant and block; refreshed live."""

    session_id: int
    rows: list[ProgressRow]
    ratings_in: int
    ratings_expected: int
    trials_marked: int
    trials_total: int

    @property
    def complete(self) -> bool:
        return self.trials_marked == self.trials_total and (
            self.ratings_in == self.ratings_expected
        )


@dataclass(frozen=True, kw_only=True)
class RunSheetPage(ConsoleContext):
    """``console/run_sheet.html``: the day's trials in order, the next one highlighted with
    who stands where, mark-trial forms, and the live rating progress. ``blind`` hides planner
    names (the view for participants' eyes). ``status_moves``: the session statuses it can
    move to now (the end-session form; empty once it ended); no move is preselected.
    ``unmarked``: trials neither completed nor aborted (ending then needs the confirmation
    box); ``can_reopen``: the session ended and the user is an admin (the reopen form).
    Each row's form: Start (scheduled), End with an outcome (running, or afterwards),
    Re-run (aborted, interrupted: a new attempt), correct (marked). ``robot``: the study has
    a robot, so Start and Re-run send the trial to it (the robot page's start; one start
    path)."""

    template: ClassVar[str] = "console/run_sheet.html"
    study_id: int
    session_id: int
    session_date: str
    status: str
    blind: bool
    groups: list[tuple[str, list[str]]]
    rows: list[RunSheetRow]
    next_trial: RunSheetRow | None
    progress: ProgressView
    status_moves: list[str] = field(default_factory=list)
    refresh_ms: int = 3000
    unmarked: int = 0
    can_reopen: bool = False
    robot: bool = False


# --------------------------------------------------------------------------- rating form
@dataclass(frozen=True, kw_only=True)
class RatingScale:
    """One 1-7 item: ``key`` (form field), ``prompt``, ``anchors`` (point -> label)."""

    key: str
    prompt: str
    anchors: dict[int, str]
    points: tuple[int, ...] = (1, 2, 3, 4, 5, 6, 7)


@dataclass(frozen=True, kw_only=True)
class RatingBlockView:
    """One rating screen. ``state``: ``open`` (trials marked, not rated), ``saved`` (the
    server has it), ``pending`` (its trials are not all marked yet), ``closed`` (the session
    is over and it was not rated)."""

    block_id: int
    order: int
    title: str
    state: str


@dataclass(frozen=True, kw_only=True)
class RatingPage:
    """``rate/form.html``: the participant's rating screens, one per block. Submissions go
    by fetch to ``endpoint`` (JSON) and are queued in localStorage while offline."""

    template: ClassVar[str] = "rate/form.html"
    code: str
    token: str
    endpoint: str
    scales: list[RatingScale]
    blocks: list[RatingBlockView]
    withdrawn: bool = False
    reload_ms: int = 10000

    @property
    def all_done(self) -> bool:
        """Every screen saved (False before the participant's session exists)."""
        return bool(self.blocks) and all(b.state == "saved" for b in self.blocks)

    @property
    def closed(self) -> bool:
        """The session is over and some screen was never saved (no more ratings)."""
        return any(b.state == "closed" for b in self.blocks)

    @property
    def waiting_for(self) -> int:
        """Screens not open yet (1 while there is no session): the page reloads itself
        now and then while this is above 0 and nothing is open."""
        return sum(b.state == "pending" for b in self.blocks) if self.blocks else 1
