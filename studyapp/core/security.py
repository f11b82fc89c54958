"""Security core: password hashing, participant tokens, session cookies, CSRF, role checks.

- Passwords: argon2id (argon2-cffi ``PasswordHasher`` defaults).
- Participant rating tokens: ``secrets.token_urlsafe(32)``; only ``sha256(token)`` is stored
  and compared with :func:`hmac.compare_digest`.
- Login sessions: server-side rows (:class:`~studyapp.models.LoginSession`, see
  :mod:`studyapp.services.accounts`) named by a random key; the Starlette ``SessionMiddleware``
  cookie (itsdangerous-signed, HttpOnly, ``SameSite=Lax``, ``Secure`` whenever served over
  HTTPS: ``settings.cookie_secure``) holds that key and a per-session CSRF token. Logout or an
  admin's revoke ends the row, so a copied cookie stops working. See :func:`login_session`.
- The audit chain's HMAC key: :func:`audit_key`.
- CSRF: :func:`csrf_token` (create or read the session's token) and :func:`verify_csrf`
  (raises :class:`~studyapp.errors.Forbidden` -> 403) for HTML forms; the JSON API also
  accepts the token in the ``X-CSRF-Token`` header for cookie-authenticated writes.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
from typing import Any

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError, VerifyMismatchError
from starlette.requests import Request

from studyapp.core.config import Settings
from studyapp.errors import Forbidden

_hasher = PasswordHasher()
_dummy: dict[str, str] = {}


def _dummy_hash() -> str:
    """A hash to verify against for unknown users (same cost as a real check); made lazily."""
    if "hash" not in _dummy:
        _dummy["hash"] = _hasher.hash("not-a-real-password-used-for-timing")
    return _dummy["hash"]

SESSION_KEY_KEY = "login_key"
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
def login_session(request: Request, login_key: str) -> None:
    """Start a fresh cookie session for ``login_key`` (drops whatever the cookie held, new
    CSRF token)."""
    request.session.clear()
    request.session[SESSION_KEY_KEY] = login_key
    request.session[SESSION_CSRF_KEY] = secrets.token_urlsafe(32)


def logout_session(request: Request) -> None:
    request.session.clear()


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


def new_login_key() -> str:
    """A fresh server-side login-session key (the cookie holds it; the database its hash)."""
    return secrets.token_urlsafe(32)


def session_login_key(request: Request) -> str | None:
    """The login-session key of the request's cookie, if any."""
    value: Any = request.session.get(SESSION_KEY_KEY) if "session" in request.scope else None
    return value if isinstance(value, str) and value else None


# --------------------------------------------------------------------------- audit key
AUDIT_KEY_FILE = "audit.key"


def audit_key(settings: Settings) -> bytes:
    """The HMAC key of the audit chain: ``settings.audit_key``, else the contents of
    ``<data folder>/audit.key``, which is generated (32 random bytes, hex, mode 0600) on first
    use. Keep the file with the database: without it old rows no longer verify."""
    if settings.audit_key is not None:
        return settings.audit_key.get_secret_value().encode("utf-8")
    path = settings.data_dir() / AUDIT_KEY_FILE
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "w") as fh:
            fh.write(secrets.token_hex(32) + "\n")
    key = path.read_text().strip()
    if len(key) < 32:
        raise ValueError(f"{path}: the audit key must be at least 32 characters")
    return key.encode("utf-8")


def audit_key_for_url(db_url: str) -> bytes:
    """:func:`audit_key` for a database URL (``CROWDNAV_AUDIT_KEY`` from the environment)."""
    return audit_key(Settings(db_url=db_url))
