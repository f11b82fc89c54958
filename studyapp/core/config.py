"""Settings of the study app: one pydantic-settings object, passed to ``create_app(settings)``.

Every field can be set from the environment with the ``CROWDNAV_`` prefix, e.g.
``CROWDNAV_PORT=8080``. The database URL is ``CROWDNAV_DATABASE_URL`` (the documented name)
or, as before, ``CROWDNAV_DB_URL`` (:data:`DB_URL_ENV`; the first one set wins), e.g.
``CROWDNAV_DATABASE_URL=postgresql+psycopg://...``.
"""

from __future__ import annotations

import os
import re
import secrets
import sys
from pathlib import Path

from pydantic import AliasChoices, Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict
from sqlalchemy.engine import make_url

DB_FILENAME = "crowdnav-study.sqlite"
#: environment variables of the database URL, in order of precedence
DB_URL_ENV = ("CROWDNAV_DATABASE_URL", "CROWDNAV_DB_URL")


def user_data_dir() -> Path:
    """The per-user data folder (``$XDG_DATA_HOME/crowdnav-study`` on Linux)."""
    if sys.platform == "win32":
        base = Path(os.environ.get("LOCALAPPDATA", Path.home() / "AppData" / "Local"))
    elif sys.platform == "darwin":
        base = Path.home() / "Library" / "Application Support"
    else:
        base = Path(os.environ.get("XDG_DATA_HOME") or Path.home() / ".local" / "share")
    return base / "crowdnav-study"


def default_db_url() -> str:
    """``sqlite:///<user data dir>/crowdnav-study.sqlite`` (the embedded default database)."""
    return f"sqlite:///{user_data_dir() / DB_FILENAME}"


class Settings(BaseSettings):
    """Study-app settings (env prefix ``CROWDNAV_``); validated when constructed."""

    model_config = SettingsConfigDict(env_prefix="CROWDNAV_", extra="ignore",
                                      populate_by_name=True)

    db_url: str = Field(
        default_factory=default_db_url, validation_alias=AliasChoices(*DB_URL_ENV),
        description="SQLAlchemy database URL; from CROWDNAV_DATABASE_URL, else "
        "CROWDNAV_DB_URL, else the embedded SQLite file in the user data folder")
    secret_key: SecretStr = Field(
        default_factory=lambda: SecretStr(secrets.token_urlsafe(32)),
        description="signs session cookies; random per process when unset (logins then end "
        "at restart): set CROWDNAV_SECRET_KEY for a persistent deployment",
    )
    session_max_age_s: int = Field(default=8 * 3600, ge=60)
    session_cookie: str = "crowdnav_session"
    https_only: bool = Field(
        default=False, description="mark the session cookie Secure (also implied by TLS "
        "files or an https public_base_url, see :attr:`cookie_secure`)")
    public_base_url: str | None = Field(
        default=None, description="the address participants reach the app at, e.g. "
        "https://study.lab.example:8443 (participant links and QR codes); default: the "
        "address of the request")
    tls_certfile: Path | None = Field(default=None, description="PEM certificate: serve HTTPS")
    tls_keyfile: Path | None = Field(default=None, description="PEM private key of tls_certfile")
    trusted_proxies: list[str] = Field(
        default_factory=list, description="addresses of reverse proxies whose "
        "X-Forwarded-For / X-Forwarded-Proto headers are believed (none by default)")
    max_body_bytes: int = Field(
        default=64 * 1024, ge=1024, description="largest request body accepted (413 above); "
        "robot telemetry has its own limit, robot_max_body_bytes")
    robot_max_body_bytes: int = Field(default=8 * 1024 * 1024, ge=1024)
    bag_max_unpacked_bytes: int = Field(
        default=512 * 1024 * 1024, ge=1024, description="a zipped bag upload may unpack to at "
        "most this many bytes in all (413 above: a zip bomb)")
    bag_max_members: int = Field(default=64, ge=1, description="a zipped bag upload may hold "
                                 "at most this many members (413 above)")
    audit_key: SecretStr | None = Field(
        default=None, description="HMAC key of the audit chain; when unset, read from (or "
        "generated into) audit.key in the data folder (see :func:`studyapp.services.audit"
        ".resolve_key`)")
    login_account_max_failures: int = Field(
        default=20, ge=1, description="failed logins for one account from any address "
        "within login_window_s that lock the account for login_lockout_s")
    login_max_failures: int = Field(default=5, ge=1)
    login_window_s: float = Field(default=15 * 60, gt=0)
    login_lockout_s: float = Field(default=15 * 60, gt=0)
    sqlite_busy_timeout_ms: int = Field(default=5000, ge=0)
    write_lock_timeout_s: float = Field(
        default=30.0, gt=0, description="wait for the in-process write lock, then HTTP 503")
    host: str = "127.0.0.1"
    port: int = Field(default=8000, ge=0, le=65535)
    auto_migrate: bool = Field(
        default=False,
        description="create_app upgrades the schema itself instead of refusing to start",
    )
    data_folder: Path | None = Field(
        default=None, description="where the app keeps its files (audit.key, matching-"
        "simulation job folders); default: the SQLite file's folder, else the user data folder")
    consent_version: str = Field(default="v1", min_length=1)
    debug: bool = False

    @field_validator("db_url")
    @classmethod
    def _url(cls, v: str) -> str:
        try:
            make_url(v)
        except Exception as exc:
            raise ValueError(f"not an SQLAlchemy database URL: {v!r}") from exc
        return v

    @field_validator("secret_key")
    @classmethod
    def _secret(cls, v: SecretStr) -> SecretStr:
        if len(v.get_secret_value()) < 16:
            raise ValueError("secret_key must be at least 16 characters")
        return v

    @field_validator("public_base_url")
    @classmethod
    def _base_url(cls, v: str | None) -> str | None:
        if v is None or v == "":
            return None
        if not re.match(r"^https?://[^/\s?#]+(/[^\s?#]*)?$", v):
            raise ValueError(f"public_base_url must be http(s)://host[:port][/path], got {v!r}")
        return v.rstrip("/")

    @model_validator(mode="after")
    def _tls_pair(self) -> Settings:
        if (self.tls_certfile is None) != (self.tls_keyfile is None):
            raise ValueError("tls_certfile and tls_keyfile go together")
        return self

    @property
    def tls(self) -> bool:
        """Whether ``crowdnav serve`` speaks HTTPS itself."""
        return self.tls_certfile is not None

    @property
    def cookie_secure(self) -> bool:
        """Cookies get ``Secure`` whenever the app is reached over HTTPS."""
        return bool(self.https_only or self.tls
                    or (self.public_base_url or "").startswith("https://"))

    def data_dir(self) -> Path:
        """``data_folder`` if set, else the folder of the SQLite file, else the per-user data
        folder (audit.key and the matching-simulation job folders live here)."""
        if self.data_folder is not None:
            return self.data_folder
        path = self.sqlite_path()
        return path.parent if path is not None else user_data_dir()

    @staticmethod
    def db_url_in_env() -> bool:
        """Whether the environment names a database URL (one of :data:`DB_URL_ENV`)."""
        return any(os.environ.get(name) for name in DB_URL_ENV)

    @property
    def is_sqlite(self) -> bool:
        return make_url(self.db_url).get_backend_name() == "sqlite"

    def sqlite_path(self) -> Path | None:
        """The database file of an SQLite URL (None for other back-ends or in-memory)."""
        url = make_url(self.db_url)
        if url.get_backend_name() != "sqlite" or not url.database or url.database == ":memory:":
            return None
        return Path(url.database)
