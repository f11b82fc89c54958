"""Security core: password hashing, participant tokens, session cookies, CSRF, role checks.

- Passwords: argon2id (argon2-cffi ``PasswordHasher`` defaults).
- Participant rating tokens: ``secrets.token_urlsafe(32)``; only ``sha256(token)`` is stored
  and compared with :func:`hmac.compare_digest`.
- Login sessions: Starlette ``SessionMiddleware`` (itsdangerous-signed cookie, HttpOnly,
  ``SameSite=Lax``, ``Secure`` when ``settings.https_only``), holding the experimenter id and a
  per-session CSRF token. See :func:`login_session` / :func:`logout_session`.
- CSRF: :func:`csrf_token` (create or read the session's token) and :func:`verify_csrf`
  (raises :class:`~studyapp.errors.Forbidden` -> 403) for HTML forms; the JSON API also
  accepts the token in the ``X-CSRF-Token`` header for cookie-authenticated writes.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
from typing import Any

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError, VerifyMismatchError
from starlette.requests import Request

from studyapp.errors import Forbidden

_hasher = PasswordHasher()
_dummy: dict[str, str] = {}


def _dummy_hash() -> str:
    """A hash to verify against for unknown users (same cost as a real check); made lazily."""
    if "hash" not in _dummy:
        _dummy["hash"] = _hasher.hash("not-a-real-password-used-for-timing")
    return _dummy["hash"]

SESSION_USER_KEY = "experimenter_id"
SESSION_CSRF_KEY = "csrf"
CSRF_HEADER = "X-CSRF-Token"
CSRF_FORM_FIELD = "csrf_token"


# --------------------------------------------------------------------------- passwords
def hash_password(password: str) -> str:
    """An argon2id hash of ``password``."""
    return _hasher.hash(password)


def verify_password(password_hash: str | None, password: str) -> bool:
    """Whether ``password`` matches ``password_hash``; a None hash still costs one verify."""
    try:
        ok = _hasher.verify(password_hash or _dummy_hash(), password)
        return ok and password_hash is not None
    except (VerifyMismatchError, VerificationError, InvalidHashError):
        return False


def password_needs_rehash(password_hash: str) -> bool:
    return _hasher.check_needs_rehash(password_hash)


# --------------------------------------------------------------------------- tokens
def new_token() -> str:
    """A fresh participant rating token (43 URL-safe characters)."""
    return secrets.token_urlsafe(32)


def hash_token(token: str) -> str:
    """The stored form of a token: sha256 hex."""
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def token_matches(token: str, token_hash: str) -> bool:
    """Constant-time comparison of ``token`` against a stored hash."""
    return hmac.compare_digest(hash_token(token), token_hash)


# --------------------------------------------------------------------------- login session
def login_session(request: Request, experimenter_id: int) -> None:
    """Start a fresh login session (drops whatever the cookie held, new CSRF token)."""
    request.session.clear()
    request.session[SESSION_USER_KEY] = int(experimenter_id)
    request.session[SESSION_CSRF_KEY] = secrets.token_urlsafe(32)


def logout_session(request: Request) -> None:
    request.session.clear()


def session_user_id(request: Request) -> int | None:
    """The logged-in experimenter id from the session cookie, if any."""
    value: Any = request.session.get(SESSION_USER_KEY) if "session" in request.scope else None
    return int(value) if isinstance(value, int) else None


# --------------------------------------------------------------------------- CSRF
def csrf_token(request: Request) -> str:
    """The session's CSRF token (created on first use); put it in every form."""
    token = request.session.get(SESSION_CSRF_KEY)
    if not isinstance(token, str) or not token:
        token = secrets.token_urlsafe(32)
        request.session[SESSION_CSRF_KEY] = token
    return token


def verify_csrf(request: Request, form_token: str | None) -> None:
    """Raise :class:`Forbidden` (403) unless ``form_token`` equals the session's token."""
    expected = request.session.get(SESSION_CSRF_KEY) if "session" in request.scope else None
    if (
        not isinstance(expected, str)
        or not form_token
        or not hmac.compare_digest(expected.encode(), form_token.encode())
    ):
        raise Forbidden("CSRF token missing or wrong; reload the page and try again")
